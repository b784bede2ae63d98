"""`rljax render FOLDER`: one episode of a run's agent as a GIF.
"""

from __future__ import annotations

from pathlib import Path

from rljax.cli.options import UsageError, log_backends, parse, positional_class
from rljax.cli.run_folder import load_run


def command_render(args: list[str]) -> int:
    """`rljax render FOLDER [--out episode.gif]`: one greedy episode of a seed's agent; the exit status."""
    import jax

    from rljax import algos
    from rljax.tools import render

    values = parse(
        positional_class("Render", "run", {
            "out": (str, "episode.gif", "GIF to write (refuses to overwrite without --overwrite)"),
            "seed_index": (int, 0, "which trained seed of the run to show"),
            "seed": (int, 0, "random seed of the episode"),
            "fps": (float, 0.0, "frames per second (default: Gymnasium's, 50 for CartPole, "
                                "15 for Acrobot, 30 for Pendulum and MountainCar)"),
            "overwrite": (bool, False, "replace an existing file"),
            "log": (str, "", "also send the GIF to the run's tracking (wandb: a video; tensorboard: an image)"),
        }),
        args, "rljax render",
    )
    backends = log_backends(values.log, "rljax render")
    path, info, ckpt = load_run(values.run)
    if ckpt.config.env_id.startswith("brax/"):
        raise UsageError(f"rljax render: {ckpt.config.env_id} cannot be drawn: {render.BRAX_REFUSAL}")
    if ckpt.config.env_id not in render.renderable_ids():
        raise UsageError(f"rljax render: {ckpt.config.env_id} cannot be drawn; drawable: "
                         + ", ".join(render.renderable_ids()))
    num_seeds = jax.tree.leaves(ckpt.state)[0].shape[0]
    if not 0 <= values.seed_index < num_seeds:
        raise UsageError(f"rljax render: --seed-index must be in 0..{num_seeds - 1}")
    if values.fps < 0:
        raise UsageError("rljax render: --fps must be positive (0: the environment's default)")
    out = Path(values.out)
    if out.exists() and not values.overwrite:
        raise UsageError(f"{out} exists; pass --overwrite to replace it")
    algo = algos.get(ckpt.algo)
    state = jax.tree.map(lambda x: x[values.seed_index], ckpt.state)
    config = ckpt.config
    # the algorithm's greedy act: int32[N] for a Discrete space, the clipped mean float[N, d] for a Box
    act = lambda s, obs, key: algo.act(config, s, obs, key)  # noqa: E731
    frames = render.rollout_frames(jax.random.key(values.seed), config.env_id, act, state)
    fps = values.fps or render.default_fps(config.env_id)
    render.save_gif(frames, out, fps=fps)
    if backends:
        from rljax.tools import tracking

        logger = tracking.open_logger(backends, path, info, name=path.name)
        try:
            logger.log_file(f"episode/seed_{values.seed_index}", out)
        finally:
            logger.close()
    print(f"{out}: {len(frames)} frames ({len(frames) - 1} steps) of {ckpt.algo} on {config.env_id}")
    return 0
