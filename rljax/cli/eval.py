"""`rljax eval FOLDER`: greedy evaluation of a run folder's final agents.
"""

from __future__ import annotations

from typing import Any

from rljax.cli.options import UsageError, log_backends, parse, positional_class
from rljax.cli.run_folder import load_run


def evaluate_seeds(algo: Any, config: Any, state: Any, num_episodes: int, seed: int) -> Any:
    """Greedy returns [seeds, episodes] of every seed's final state."""
    import jax

    from rljax.runtime import engine

    num_seeds = jax.tree.leaves(state)[0].shape[0]
    keys = jax.random.split(jax.random.key(seed + 10_007), num_seeds)
    return engine.evaluate_members(algo, config, keys, state, num_episodes)


def command_eval(args: list[str]) -> int:
    """`rljax eval FOLDER [--episodes N] [--seed S]`: each seed's mean greedy return and their IQM; the exit status."""
    from rljax import algos
    from rljax.core import stats

    values = parse(
        positional_class("Eval", "run", {
            "episodes": (int, 100, "greedy evaluation episodes per seed"),
            "seed": (int, 1, "evaluation random seed"),
            "log": (str, "", "add the returns to the run's tracking (tensorboard, wandb) at its last env step"),
        }),
        args, "rljax eval",
    )
    if values.episodes < 1:
        raise UsageError("rljax eval: --episodes must be a positive integer")
    backends = log_backends(values.log, "rljax eval")
    path, info, ckpt = load_run(values.run)
    algo = algos.get(ckpt.algo)
    returns = evaluate_seeds(algo, ckpt.config, ckpt.state, values.episodes, values.seed)
    per_seed = returns.mean(axis=1)
    if backends:
        import numpy as np

        from rljax.tools import tracking

        logger = tracking.open_logger(backends, path, info, name=path.name)
        try:
            tracking.log_evaluation(logger, per_seed, int(np.asarray(ckpt.metrics["env_steps"])[0, -1]))
        finally:
            logger.close()
    score, low, high = stats.iqm_ci(per_seed)
    for s, value in enumerate(per_seed):
        print(f"seed {s}: mean return {value:.2f} over {values.episodes} episodes")
    print(
        f"{ckpt.algo} {ckpt.config.env_id}: mean {per_seed.mean():.2f}, IQM {score:.2f} "
        f"(95% CI [{low:.2f}, {high:.2f}]), min {per_seed.min():.2f}, max {per_seed.max():.2f}"
    )
    return 0
