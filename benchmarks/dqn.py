"""DQN benchmark: 8 vmapped seeds at the default Config, greedy evaluation, speed and memory.

    python -m benchmarks.dqn --env CartPole-v1
    python -m benchmarks.dqn --env Acrobot-v1 --purejaxrl /path/to/purejaxrl   # side by side

Writes results/dqn_<env>.json and results/dqn_<env>.png. `--purejaxrl` runs PureJaxRL's
`dqn.py` from that checkout on the same rljax environment in the same process (needs flashbax:
run this script with a Python that has it), so the two speeds come from one machine state.
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import rljax
from benchmarks._common import finish, provenance
from benchmarks._common import summarize as summary
from rljax.algos import dqn
from rljax.core.evaluate import episode_returns

ROOT = Path(__file__).resolve().parent.parent


CPU_SECONDS: dict[str, float] = {}


def timed_compile_and_run(fn, *args, label: str = ""):
    """(outputs, compile seconds, run seconds, compiled) for jax.jit(fn)(*args).

    Also records the process CPU seconds of the run in CPU_SECONDS[label]: on a shared, loaded
    machine CPU time compares two programs more fairly than wall time does.
    """
    start = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - start
    start, cpu_start = time.perf_counter(), time.process_time()
    out = jax.block_until_ready(compiled(*args))
    CPU_SECONDS[label] = time.process_time() - cpu_start
    return out, compile_s, time.perf_counter() - start, compiled


def memory_of(compiled) -> dict:
    """XLA's memory analysis of a compiled program, in MiB (None where unavailable)."""
    try:
        analysis = compiled.memory_analysis()
    except Exception:  # not every backend provides it
        return {}
    fields = ("argument_size_in_bytes", "output_size_in_bytes", "temp_size_in_bytes",
              "generated_code_size_in_bytes")
    return {f.replace("_in_bytes", "_mib"): getattr(analysis, f, 0) / 2**20 for f in fields}


def maxrss_mib() -> float:
    """Peak resident memory of this process so far (Linux ru_maxrss is KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def curve(env_steps: np.ndarray, returns: np.ndarray, points: int = 200):
    """Subsampled x [P] and per-seed returns [S, P] for plotting."""
    index = np.linspace(0, returns.shape[-1] - 1, min(points, returns.shape[-1])).astype(int)
    return env_steps[index], returns[:, index]


def bootstrap_band(per_seed: np.ndarray, resamples: int = 2000, seed: int = 0):
    """Pointwise 95% bootstrap band of the mean over seeds, per_seed [S, P]."""
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, per_seed.shape[0], size=(resamples, per_seed.shape[0]))
    means = per_seed[draws].mean(axis=1)
    return np.percentile(means, 2.5, axis=0), np.percentile(means, 97.5, axis=0)


def run_rljax(config: dqn.Config, num_seeds: int, eval_episodes: int) -> dict:
    keys = jax.random.split(jax.random.key(0), num_seeds)
    (state, metrics), compile_s, run_s, compiled = timed_compile_and_run(
        jax.vmap(dqn.train, in_axes=(0, None)), keys, config, label="rljax_8"
    )
    rss_after_sweep = maxrss_mib()
    steps = config.num_iterations * config.steps_per_iteration
    eval_keys = jax.random.split(jax.random.key(1), num_seeds)
    returns = jax.jit(
        jax.vmap(lambda k, s: dqn.evaluate(k, config, s, eval_episodes), in_axes=(0, 0))
    )(eval_keys, state)
    (_, single_metrics), single_compile_s, single_run_s, _ = timed_compile_and_run(
        dqn.train, jax.random.key(0), config, label="rljax_1"
    )
    del single_metrics
    env_steps = np.asarray(metrics["env_steps"][0])
    x, per_seed = curve(env_steps, np.asarray(metrics["episode_return"]))
    return {
        "eval_returns_per_seed_mean": summary(np.asarray(returns).mean(axis=1)),
        "eval_returns_all_episodes": summary(np.asarray(returns)),
        "diverged_seeds": int(np.asarray(metrics["diverged"][:, -1]).sum()),
        "final_train_episode_return": np.asarray(metrics["episode_return"][:, -1]).tolist(),
        "compile_s_8_seeds": compile_s,
        "run_s_8_seeds": run_s,
        "env_steps_per_s_8_seeds": num_seeds * steps / run_s,
        "compile_s_1_seed": single_compile_s,
        "run_s_1_seed": single_run_s,
        "env_steps_per_s_1_seed": steps / single_run_s,
        "env_steps_per_cpu_s_8_seeds": num_seeds * steps / CPU_SECONDS["rljax_8"],
        "env_steps_per_cpu_s_1_seed": steps / CPU_SECONDS["rljax_1"],
        "peak_rss_mib_after_8_seed_run": rss_after_sweep,
        "compiled_memory_8_seeds": memory_of(compiled),
        "curve": {"env_steps": x.tolist(), "episode_return": per_seed.tolist()},
    }


def run_purejaxrl(path: str, config: dqn.Config, num_seeds: int, eval_episodes: int) -> dict:
    from benchmarks import _purejaxrl_dqn

    module = _purejaxrl_dqn.load(path)
    train = module.make_train(_purejaxrl_dqn.config_from(config))
    keys = jax.random.split(jax.random.PRNGKey(0), num_seeds)
    out, compile_s, run_s, _ = timed_compile_and_run(jax.vmap(train), keys, label="purejaxrl_8")
    steps = int(config.total_timesteps // config.num_envs) * config.num_envs
    env, env_params = rljax.make(config.env_id)
    network = module.QNetwork(action_dim=env.num_actions)
    params = out["runner_state"][0].params

    def act(p, obs, key):
        return jnp.argmax(network.apply(p, obs), axis=-1).astype(jnp.int32)

    eval_keys = jax.random.split(jax.random.key(1), num_seeds)
    returns = jax.jit(
        jax.vmap(lambda k, p: episode_returns(k, act, p, env, env_params, eval_episodes))
    )(eval_keys, params)
    single, single_compile_s, single_run_s, _ = timed_compile_and_run(
        train, jax.random.PRNGKey(0), label="purejaxrl_1"
    )
    del single
    timesteps = np.asarray(out["metrics"]["timesteps"][0])
    x, per_seed = curve(timesteps, np.asarray(out["metrics"]["returns"]))
    return {
        "eval_returns_per_seed_mean": summary(np.asarray(returns).mean(axis=1)),
        "eval_returns_all_episodes": summary(np.asarray(returns)),
        "compile_s_8_seeds": compile_s,
        "run_s_8_seeds": run_s,
        "env_steps_per_s_8_seeds": num_seeds * steps / run_s,
        "compile_s_1_seed": single_compile_s,
        "run_s_1_seed": single_run_s,
        "env_steps_per_s_1_seed": steps / single_run_s,
        "env_steps_per_cpu_s_8_seeds": num_seeds * steps / CPU_SECONDS["purejaxrl_8"],
        "env_steps_per_cpu_s_1_seed": steps / CPU_SECONDS["purejaxrl_1"],
        "note": "PureJaxRL's seeding bug (purejaxrl#35) makes its vmapped seeds share network "
        "init and exploration keys; its curve is the mean over envs of the last finished "
        "episode's return, a different statistic from rljax's.",
        "curve": {"env_steps": x.tolist(), "episode_return": per_seed.tolist()},
    }


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, color in (("rljax", "C0"), ("purejaxrl", "C1")):
        if name not in result:
            continue
        data = result[name]["curve"]
        x = np.asarray(data["env_steps"])
        per_seed = np.asarray(data["episode_return"])
        low, high = bootstrap_band(per_seed)
        label = f"{name} (mean of {len(per_seed)} seeds)"
        ax.plot(x, per_seed.mean(axis=0), color=color, label=label)
        ax.fill_between(x, low, high, color=color, alpha=0.25)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("training episode return")
    ax.set_title(f"DQN on {result['env_id']} (95% bootstrap band)")
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.dqn", description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="CartPole-v1", choices=["CartPole-v1", "Acrobot-v1"])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--total-timesteps", type=int, default=None, help="default: Config's")
    parser.add_argument("--purejaxrl", default=None, help="path of a PureJaxRL checkout")
    parser.add_argument("--out", default=None, help="JSON path (default results/dqn_<env>.json)")
    args = parser.parse_args()

    overrides = {} if args.total_timesteps is None else {"total_timesteps": args.total_timesteps}
    # PureJaxRL's config (rljax's default departs in lr and batch size): the peer comparison
    config = dqn.Config(env_id=args.env, **dqn.REFERENCE_DEFAULTS, **overrides)
    out = Path(args.out) if args.out else ROOT / "results" / f"dqn_{args.env}.json"
    result = {
        "env_id": args.env,
        "config": rljax.core.config.to_dict(config),
        "num_seeds": args.seeds,
        "eval_episodes": args.eval_episodes,
        "provenance": provenance(args.purejaxrl),
    }
    result["rljax"] = run_rljax(config, args.seeds, args.eval_episodes)
    if args.purejaxrl:
        result["purejaxrl"] = run_purejaxrl(args.purejaxrl, config, args.seeds, args.eval_episodes)
        for n in ("1_seed", "8_seeds"):
            for unit in ("s", "cpu_s"):
                key = f"env_steps_per_{unit}_{n}"
                result[f"speedup_vs_purejaxrl_per_{unit}_{n}"] = (
                    result["rljax"][key] / result["purejaxrl"][key]
                )
    finish(result["provenance"])
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    plot(result, out.with_suffix(".png"))
    printable = {k: v for k, v in result.items()
                 if k not in ("rljax", "purejaxrl", "config", "provenance")}
    for name in ("rljax", "purejaxrl"):
        if name in result:
            r = result[name]
            s = r["eval_returns_per_seed_mean"]
            print(f"{name}: eval return per seed mean {s['mean']:.1f} (min {s['min']:.1f}, "
                  f"max {s['max']:.1f}, IQM {s['iqm']:.1f}, 95% CI {s['mean_ci95'][0]:.1f}.."
                  f"{s['mean_ci95'][1]:.1f}); "
                  f"{r['env_steps_per_s_1_seed']:.0f} env steps/s 1 seed, "
                  f"{r['env_steps_per_s_8_seeds']:.0f} aggregate {result['num_seeds']} seeds "
                  f"(per CPU second: {r['env_steps_per_cpu_s_1_seed']:.0f} / "
                  f"{r['env_steps_per_cpu_s_8_seeds']:.0f}); compile "
                  f"{r['compile_s_8_seeds']:.1f}s (all seeds) {r['compile_s_1_seed']:.1f}s (1)")
    print(json.dumps(printable, indent=1))
    print(f"wrote {out} and {out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
