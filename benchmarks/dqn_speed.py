"""DQN speed only: rljax and PureJaxRL, 1 and 8 seeds, compiled once, timed best-of-N interleaved.

    python benchmarks/dqn_speed.py --env CartPole-v1 --total-timesteps 100000 \
        --purejaxrl /path/to/purejaxrl

Interleaving the four programs and keeping each one's best wall time (and CPU time) compares
them under the same machine state, which a single long run on a shared machine does not.
Without `--purejaxrl` only rljax's two programs run. Writes results/dqn_speed_<env>.json
(every program's best times and rates, the speed ratios, provenance).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402

import _common  # noqa: E402
from rljax.algos import dqn  # noqa: E402
from rljax.config import to_dict  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--total-timesteps", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seeds", type=int, default=8, help="seeds of the vmapped programs")
    parser.add_argument("--purejaxrl", default=None, help="path of a PureJaxRL checkout")
    parser.add_argument("--out", default=None, help="JSON path (default results/dqn_speed_<env>.json)")
    args = parser.parse_args()

    provenance = _common.provenance(args.purejaxrl)
    config = dqn.Config(env_id=args.env, total_timesteps=args.total_timesteps)
    programs = {}
    if args.purejaxrl:
        import _purejaxrl_dqn

        peer_train = _purejaxrl_dqn.load(args.purejaxrl).make_train(
            _purejaxrl_dqn.config_from(config))
        programs["purejaxrl_1_seed"] = (peer_train, (jax.random.PRNGKey(0),), 1)
    programs["rljax_1_seed"] = (dqn.train, (jax.random.key(0), config), 1)
    if args.purejaxrl:
        programs[f"purejaxrl_{args.seeds}_seeds"] = (
            jax.vmap(peer_train), (jax.random.split(jax.random.PRNGKey(0), args.seeds),), args.seeds)
    programs[f"rljax_{args.seeds}_seeds"] = (
        jax.vmap(dqn.train, in_axes=(0, None)),
        (jax.random.split(jax.random.key(0), args.seeds), config), args.seeds)
    compiled, compile_s = {}, {}
    for name, (fn, call_args, _) in programs.items():
        start = time.perf_counter()
        compiled[name] = jax.jit(fn).lower(*call_args).compile()
        compile_s[name] = time.perf_counter() - start
    best = {name: [float("inf"), float("inf")] for name in programs}
    for _ in range(args.repeats):
        for name, (_, call_args, _) in programs.items():
            wall, cpu = time.perf_counter(), time.process_time()
            jax.block_until_ready(compiled[name](*call_args))
            best[name][0] = min(best[name][0], time.perf_counter() - wall)
            best[name][1] = min(best[name][1], time.process_time() - cpu)
    _common.finish(provenance)

    steps = config.num_iterations * config.steps_per_iteration
    result = {
        "env_id": args.env,
        "config": to_dict(config),
        "env_steps_per_seed": steps,
        "repeats": args.repeats,
        "programs": {
            name: {"num_seeds": seeds, "compile_s": compile_s[name], "best_run_s": best[name][0],
                   "best_process_cpu_s": best[name][1],
                   "env_steps_per_s": seeds * steps / best[name][0],
                   "env_steps_per_cpu_s": seeds * steps / best[name][1]}
            for name, (_, _, seeds) in programs.items()
        },
        "provenance": provenance,
    }
    if args.purejaxrl:
        for n in ("1_seed", f"{args.seeds}_seeds"):
            ours, peer = result["programs"][f"rljax_{n}"], result["programs"][f"purejaxrl_{n}"]
            result[f"speed_ratio_rljax_over_purejaxrl_{n}"] = (
                ours["env_steps_per_s"] / peer["env_steps_per_s"])
            result[f"cpu_speed_ratio_rljax_over_purejaxrl_{n}"] = (
                ours["env_steps_per_cpu_s"] / peer["env_steps_per_cpu_s"])

    print(f"{args.env}, {steps} env steps per seed, best of {args.repeats}, load average "
          f"{provenance['load_average_before']} before, {provenance['load_average_after']} after")
    for name, figures in result["programs"].items():
        print(f"{name:18s}: {figures['env_steps_per_s']:8.0f} env steps/s wall, "
              f"{figures['env_steps_per_cpu_s']:8.0f} per CPU second")
    out = Path(args.out) if args.out else _common.RESULTS_DIR / f"dqn_speed_{args.env}.json"
    _common.write_json(out, result)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
