#!/usr/bin/env python
"""Memory of 64 vmapped seeds: XLA's buffer sizes of the compiled program and the peak RSS.

    python -m benchmarks.memory                 # PPO and DQN, 64 seeds, CartPole-v1
    python -m benchmarks.memory --seeds 64 --out results/memory.json
    python -m benchmarks.memory --baseline before.json   # embed an earlier commit's run beside

Each algorithm runs in a fresh child process (so the peak resident set size is that program's
alone): it compiles `jit(vmap(train))` for the seeds, reads XLA's memory analysis (argument,
output and temporary "scratch" bytes), runs it once and reports the child's peak RSS. Budgets
are short (the buffers do not grow with the number of iterations, apart from the per-iteration
metrics); configs are otherwise the defaults. Writes results/memory.json with the machine.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
from pathlib import Path

BUDGETS = {"ppo": 51_200, "dqn": 20_000}


def child(algo_name: str, num_seeds: int) -> None:
    """Compile and run one program; print its memory figures as one JSON line."""
    import time

    import jax

    from rljax.algos import dqn, ppo

    module = {"ppo": ppo, "dqn": dqn}[algo_name]
    # DQN at PureJaxRL's config, as the speed comparisons (and earlier memory figures) use
    reference = getattr(module, "REFERENCE_DEFAULTS", {})
    config = module.Config(env_id="CartPole-v1", total_timesteps=BUDGETS[algo_name], **reference)
    keys = jax.random.split(jax.random.key(0), num_seeds)
    compiled = jax.jit(jax.vmap(lambda key: module.train(key, config))).lower(keys).compile()
    analysis = compiled.memory_analysis()
    start = time.perf_counter()
    jax.block_until_ready(compiled(keys))
    seconds = time.perf_counter() - start
    figures = {
        "algo": algo_name,
        "num_seeds": num_seeds,
        "total_timesteps_per_seed": BUDGETS[algo_name],
        "argument_bytes": int(analysis.argument_size_in_bytes),
        "output_bytes": int(analysis.output_size_in_bytes),
        "temp_bytes": int(analysis.temp_size_in_bytes),
        "generated_code_bytes": int(analysis.generated_code_size_in_bytes),
        "run_s": seconds,
        "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
    }
    print("MEMORY " + json.dumps(figures), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.memory", description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=64)
    parser.add_argument("--algos", nargs="+", default=["ppo", "dqn"], choices=["ppo", "dqn"])
    parser.add_argument("--out", default=None)
    parser.add_argument("--baseline", default=None,
                        help="a results file this script wrote at another commit, kept under "
                             "'baseline' with its provenance (for before/after)")
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child, args.seeds)
        return

    from benchmarks import _common

    provenance = _common.provenance()
    results = {}
    for algo_name in args.algos:
        done = subprocess.run([sys.executable, "-m", __spec__.name, "--child", algo_name, "--seeds",
                               str(args.seeds)], capture_output=True, text=True, check=True)
        line = next(x for x in done.stdout.splitlines() if x.startswith("MEMORY "))
        results[algo_name] = json.loads(line[len("MEMORY "):])
        r = results[algo_name]
        print(f"{algo_name}: {args.seeds} seeds: XLA temp {r['temp_bytes'] / 2**20:.1f} MiB, "
              f"arguments {r['argument_bytes'] / 2**20:.2f} MiB, outputs "
              f"{r['output_bytes'] / 2**20:.2f} MiB, peak RSS {r['peak_rss_bytes'] / 2**20:.0f} MiB "
              f"(run {r['run_s']:.1f} s)", flush=True)
    _common.finish(provenance)
    out = Path(args.out) if args.out else _common.RESULTS_DIR / "memory.json"
    payload = {"programs": results, "provenance": provenance}
    if args.baseline:
        payload["baseline"] = json.loads(Path(args.baseline).read_text())
        for algo_name, now in results.items():
            before = payload["baseline"]["programs"].get(algo_name)
            if before:
                print(f"{algo_name}: XLA temp {before['temp_bytes'] / 2**20:.1f} -> "
                      f"{now['temp_bytes'] / 2**20:.1f} MiB, peak RSS "
                      f"{before['peak_rss_bytes'] / 2**20:.0f} -> {now['peak_rss_bytes'] / 2**20:.0f} MiB")
    _common.write_json(out, payload)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
