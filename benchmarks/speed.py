#!/usr/bin/env python
"""Training throughput of rljax beside PureJaxRL: PPO or DQN, 1 and N vmapped seeds, one process.

    python -m benchmarks.speed --algo ppo --purejaxrl /path/to/purejaxrl
    python -m benchmarks.speed --algo dqn --purejaxrl /path/to/purejaxrl   # needs flashbax
    python -m benchmarks.speed --algo ppo --env Acrobot-v1 --seeds 1 8

Every program is compiled ahead of time (`jit(...).lower(...).compile()`), then the programs
are run in turn, round after round (alternating, so that a change in the machine's load falls
on all of them alike), and each one's median wall time over the rounds is kept. Configs are
rljax's defaults, which are PureJaxRL's own CartPole settings; PureJaxRL is loaded from the
given checkout at run time and given rljax's environments (the same dynamics on both sides).
Writes results/<algo>_speed_<env>.json: per program compile seconds, every round's wall and
CPU seconds, the median, env steps/s (aggregate over seeds), the ratios, and the machine.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import jax

from benchmarks import _common
from rljax.algos import dqn, ppo
from rljax.core.config import to_dict

DEFAULT_TIMESTEPS = {"ppo": 204_800, "dqn": 100_000}


def programs_for(algo: str, config, seed_counts: list[int], purejaxrl: str | None) -> dict:
    """name -> (function, example arguments, number of seeds), rljax's and the peer's."""
    module = ppo if algo == "ppo" else dqn
    peer_train = None
    if purejaxrl:
        if algo == "ppo":
            from benchmarks import ppo as ppo_benchmark  # PureJaxRL's PPO on our envs

            peer_module, _ = ppo_benchmark.load_purejaxrl(purejaxrl)
            peer_train = peer_module.make_train(ppo_benchmark.purejaxrl_config(config))
        else:
            from benchmarks import _purejaxrl_dqn

            peer_train = _purejaxrl_dqn.load(purejaxrl).make_train(
                _purejaxrl_dqn.config_from(config))
    programs = {}
    for seeds in seed_counts:
        label = "1_seed" if seeds == 1 else f"{seeds}_seeds"
        ours = lambda key: module.train(key, config)  # noqa: E731
        if seeds == 1:
            programs[f"rljax_{label}"] = (ours, jax.random.key(0), 1)
        else:
            programs[f"rljax_{label}"] = (
                jax.vmap(ours), jax.random.split(jax.random.key(0), seeds), seeds)
        if peer_train is not None:
            if seeds == 1:
                programs[f"purejaxrl_{label}"] = (peer_train, jax.random.PRNGKey(0), 1)
            else:
                programs[f"purejaxrl_{label}"] = (
                    jax.vmap(peer_train), jax.random.split(jax.random.PRNGKey(0), seeds), seeds)
    return programs


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.speed", description=__doc__.splitlines()[0])
    parser.add_argument("--algo", choices=["ppo", "dqn"], default="ppo")
    parser.add_argument("--env", default="CartPole-v1", choices=["CartPole-v1", "Acrobot-v1"])
    parser.add_argument("--total-timesteps", type=int, default=None,
                        help="env steps per seed (default: ppo 204800, dqn 100000)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 8])
    parser.add_argument("--repeats", type=int, default=3, help="rounds; the median is kept")
    parser.add_argument("--purejaxrl", default=None, help="path of a PureJaxRL checkout")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()

    total = args.total_timesteps or DEFAULT_TIMESTEPS[args.algo]
    module = ppo if args.algo == "ppo" else dqn
    # PureJaxRL's own configs on both sides (DQN's rljax default departs in two fields)
    reference = getattr(module, "REFERENCE_DEFAULTS", {})
    config = module.Config(env_id=args.env, total_timesteps=total, **reference)
    steps = config.num_iterations * config.steps_per_iteration
    provenance = _common.provenance(args.purejaxrl)
    # cores this process may run on: `taskset -c 0 python -m benchmarks.speed ...` gives 1
    settings = {"xla_flags": os.environ.get("XLA_FLAGS", ""), "cpu_devices": jax.local_device_count(),
                "cpu_affinity": _common.usable_cores()}
    programs = programs_for(args.algo, config, args.seeds, args.purejaxrl)

    compiled, compile_s = {}, {}
    for name, (fn, keys, _) in programs.items():
        start = time.perf_counter()
        compiled[name] = jax.jit(fn).lower(keys).compile()
        compile_s[name] = time.perf_counter() - start
        print(f"  {name:20s} compile {compile_s[name]:6.2f} s", flush=True)
    for name, (_, keys, _) in programs.items():  # one untimed run each: page in, warm caches
        jax.block_until_ready(compiled[name](keys))
    walls = {name: [] for name in programs}
    cpus = {name: [] for name in programs}
    for _ in range(args.repeats):
        for name, (_, keys, _) in programs.items():
            wall, cpu = time.perf_counter(), time.process_time()
            jax.block_until_ready(compiled[name](keys))
            walls[name].append(time.perf_counter() - wall)
            cpus[name].append(time.process_time() - cpu)
    _common.finish(provenance)

    result = {"algo": args.algo, "env_id": args.env, "config": to_dict(config),
              "env_steps_per_seed": steps, "rounds": args.repeats, "settings": settings,
              "programs": {}, "provenance": provenance}
    print(f"{args.algo} {args.env}: {steps} env steps per seed, median of {args.repeats} "
          f"alternating rounds; XLA_FLAGS={settings['xla_flags']!r}; load "
          f"{provenance['load_average_before']} -> {provenance['load_average_after']}")
    for name, (_, _, seeds) in programs.items():
        median = statistics.median(walls[name])
        entry = {"num_seeds": seeds, "compile_s": compile_s[name], "run_s": walls[name],
                 "process_cpu_s": cpus[name], "median_run_s": median,
                 "env_steps_per_s": seeds * steps / median,
                 "cores_used": statistics.median(cpus[name]) / median}
        result["programs"][name] = entry
        print(f"  {name:20s} {entry['env_steps_per_s']:9.0f} env steps/s (aggregate)  "
              f"median {median:6.2f} s  cores used {entry['cores_used']:.2f}")
    ratios = {}
    for seeds in args.seeds:
        label = "1_seed" if seeds == 1 else f"{seeds}_seeds"
        if f"purejaxrl_{label}" in result["programs"]:
            ratios[label] = (result["programs"][f"rljax_{label}"]["env_steps_per_s"]
                             / result["programs"][f"purejaxrl_{label}"]["env_steps_per_s"])
            print(f"  rljax / PureJaxRL, {label}: {ratios[label]:.2f}x")
    result["speed_ratio_rljax_over_purejaxrl"] = ratios
    if len(args.seeds) > 1 and 1 in args.seeds:
        one = result["programs"]["rljax_1_seed"]["env_steps_per_s"]
        result["rljax_many_over_one_seed"] = {
            f"{s}_seeds": result["programs"][f"rljax_{s}_seeds"]["env_steps_per_s"] / one
            for s in args.seeds if s != 1}
        print(f"  rljax aggregate N seeds / 1 seed: {result['rljax_many_over_one_seed']}")
    out = Path(args.out) if args.out else _common.RESULTS_DIR / f"{args.algo}_speed_{args.env}.json"
    _common.write_json(out, result)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
