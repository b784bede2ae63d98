"""Aggregate env steps/s of PPO and DQN seed sweeps on 1 vs 2 CPU devices, and sweep memory.

Each measurement runs in a fresh process (XLA's device count is fixed when jax starts):
`--xla_force_host_platform_device_count=D` splits this CPU into D devices and `rljax.runtime.sweep`
shards the vmapped seeds over them. Writes results/sweep_scaling.json.

    python -m benchmarks.sweep_scaling [--seeds 8 32] [--ppo-steps 100000] [--dqn-steps 100000]
        [--out results/sweep_scaling.json]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def worker(algo_name: str, devices: int, seeds: int, steps: int, compile_only: bool) -> dict:
    os.environ["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    import dataclasses

    import jax
    import numpy as np

    from rljax import algos
    from rljax.runtime import engine, sweep

    algo = algos.get(algo_name)
    # DQN at PureJaxRL's config, as the speed comparisons use
    reference = getattr(algo, "REFERENCE_DEFAULTS", {})
    config = dataclasses.replace(algo.Config(**reference), total_timesteps=steps)
    if algo_name == "dqn":
        # keep the defaults' proportions inside the shorter budget
        config = dataclasses.replace(config, learning_starts=min(config.learning_starts, steps // 10))
    keys = jax.random.split(jax.random.key(0), seeds)
    configs = sweep.config_lib.stack([config] * seeds)
    if compile_only:
        # the sweep's own program (100 evaluation episodes), compiled as sweep compiles it
        compiled, _, _, _ = engine.compile_members(algo, keys, configs, 100)
        memory = compiled.memory_analysis()
        return {
            "algo": algo_name, "seeds": seeds, "devices": devices, "steps_per_seed": steps,
            "temp_bytes": memory.temp_size_in_bytes, "output_bytes": memory.output_size_in_bytes,
            "argument_bytes": memory.argument_size_in_bytes,
            "estimated_by_sweep_check": sweep.check_memory(algo, config, seeds, 100, jax.devices()),
        }
    states, metrics, returns, timing = engine.run_members(algo, keys, configs, 100)
    env_steps = int(np.asarray(metrics["env_steps"])[:, -1].sum())
    return {
        "algo": algo_name, "seeds": seeds, "devices": devices, "steps_per_seed": steps,
        "compile_s": timing["compile_s"], "run_s": timing["run_s"],
        "env_steps_per_s": env_steps / timing["run_s"],
        "mean_eval_return": float(np.asarray(returns).mean()),
        "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
    }


def measure(*args: str) -> dict:
    done = subprocess.run([sys.executable, "-m", __spec__.name, "--worker", *args], capture_output=True,
                          text=True)
    if done.returncode != 0:
        raise RuntimeError(done.stderr[-3000:])
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.sweep_scaling", description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[8, 32])
    parser.add_argument("--ppo-steps", type=int, default=100_000, help="env steps per seed for PPO")
    parser.add_argument("--dqn-steps", type=int, default=100_000, help="env steps per seed for DQN")
    parser.add_argument("--memory-seeds", type=int, default=64)
    parser.add_argument("--memory-steps", type=int, default=500_000,
                        help="env steps per seed of the compile-only memory measurement")
    parser.add_argument("--out", default=os.path.join(ROOT, "results", "sweep_scaling.json"))
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--algo"), parser.add_argument("--devices", type=int)
    parser.add_argument("--steps", type=int), parser.add_argument("--compile-only", action="store_true")
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(args.algo, args.devices, args.seeds[0], args.steps, args.compile_only)))
        return

    from rljax.tools import machine

    provenance = machine.provenance()
    rows = []
    for algo, steps in (("ppo", args.ppo_steps), ("dqn", args.dqn_steps)):
        for seeds in args.seeds:
            pair = {}
            for devices in (1, 2):
                row = measure("--algo", algo, "--devices", str(devices), "--seeds", str(seeds), "--steps", str(steps))
                rows.append(row)
                pair[devices] = row
                print(f"{algo} seeds={seeds} devices={devices}: {row['env_steps_per_s']:,.0f} env steps/s "
                      f"(compile {row['compile_s']:.1f} s, run {row['run_s']:.1f} s, peak RSS "
                      f"{row['peak_rss_bytes'] / 2**20:.0f} MiB)", flush=True)
            speedup = pair[2]["env_steps_per_s"] / pair[1]["env_steps_per_s"]
            pair[2]["speedup_vs_1_device"] = speedup
            print(f"{algo} seeds={seeds}: second core speed-up {speedup:.2f}x", flush=True)
    memory = []
    for algo, steps in (("ppo", args.memory_steps), ("dqn", args.memory_steps)):
        row = measure("--algo", algo, "--devices", "1", "--seeds", str(args.memory_seeds), "--steps", str(steps), "--compile-only")
        memory.append(row)
        print(f"{algo} {args.memory_seeds} seeds (defaults, {steps:,} steps): XLA temp {row['temp_bytes'] / 2**20:.1f} MiB, "
              f"outputs {row['output_bytes'] / 2**20:.1f} MiB; sweep's pre-compile estimate "
              f"{row['estimated_by_sweep_check'] / 2**20:.1f} MiB", flush=True)
    machine.finish(provenance)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as handle:
        json.dump({"scaling": rows, "memory": memory, "provenance": provenance}, handle, indent=2)
    print("wrote", args.out)


if __name__ == "__main__":
    main()
