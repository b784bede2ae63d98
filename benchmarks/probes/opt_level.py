#!/usr/bin/env python
"""rljax's training programs compiled with XLA's default options and with rljax's own
(`rljax.runtime.cache.compiler_options()`: LLVM -O2 instead of -O3): compile time, run time, same bits?

    python -m benchmarks.probes.opt_level [--repeats 3] [--seeds 1 8]
    python -m benchmarks.probes.opt_level --ir-sizes --seeds 8   # what LLVM makes of each program

`--ir-sizes` runs nothing: it compiles each program with XLA's dump on (`xla_dump_to`, as a
compile option of that program only) and records the size of the optimised LLVM IR of all its
kernels and its largest kernel, for each option set (results/probes/opt_level_ir.json).

PPO and DQN at PureJaxRL's CartPole-v1 configs as benchmarks/speed.py runs them (PPO 204,800 and
DQN 100,000 env steps per seed), REINFORCE at its defaults for 102,400 env steps; 1 and 8
vmapped seeds. All programs are compiled ahead of time in this one process, then run in turn,
round after round (alternating), and each one's median wall time is kept. Whether the two
option sets give the same bits is decided on every output leaf of the run, and whether XLA
made the same optimised HLO of them (metadata dropped). Compile times
here are only indicative (the second compile of a program reuses jax's trace of it, which
favours XLA's defaults, compiled second); benchmarks/compile_time.py times compiles in fresh processes. Writes
results/probes/opt_level.json with the machine.
"""

from __future__ import annotations

import argparse
import hashlib
import re
import statistics
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from benchmarks import _common
from rljax.runtime import cache
from rljax.algos import dqn, ppo, reinforce

CONFIGS = {
    "ppo": (ppo, dict(total_timesteps=204_800)),
    "dqn": (dqn, dict(total_timesteps=100_000, **dqn.REFERENCE_DEFAULTS)),
    "reinforce": (reinforce, dict(total_timesteps=102_400)),
}


def digest(tree) -> str:
    """SHA-256 of every leaf's bytes (PRNG keys as their raw data)."""
    h = hashlib.sha256()
    for leaf in jax.tree.leaves(tree):
        if jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key):
            leaf = jax.random.key_data(leaf)
        h.update(np.asarray(leaf).tobytes())
    return h.hexdigest()


def llvm_ir_sizes(fn, keys, options: dict) -> dict:
    """Bytes of optimised LLVM IR XLA generates for `fn` (all kernels, and the largest one)."""
    with tempfile.TemporaryDirectory() as folder:
        jax.jit(fn).lower(keys).compile({**options, "xla_dump_to": folder})
        sizes = {path.name.split(".", 2)[-1]: path.stat().st_size
                 for path in Path(folder).glob("*.ir-with-opt.ll")}
    largest = max(sizes, key=sizes.get)
    return {"kernels": len(sizes), "total_bytes": sum(sizes.values()), "largest_kernel": largest,
            "largest_kernel_bytes": sizes[largest]}


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.probes.opt_level",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 8])
    parser.add_argument("--algos", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument("--ir-sizes", action="store_true", help="record LLVM IR sizes; run nothing")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    out = Path(args.out or _common.PROBE_RESULTS_DIR
               / ("opt_level_ir.json" if args.ir_sizes else "opt_level.json"))

    provenance = _common.provenance()
    # rljax's options compile first, so the order can only favour XLA's defaults
    option_sets = {"rljax": cache.compiler_options(), "xla_default": {}}
    programs, steps, ir_sizes = {}, {}, {}
    jax.jit(lambda x: x + 1).lower(1.0).compile()  # XLA's one-time start-up costs, no program's
    for algo in args.algos:
        module, fields = CONFIGS[algo]
        config = module.Config(env_id="CartPole-v1", **fields)
        steps[algo] = config.num_iterations * config.steps_per_iteration
        train = lambda key, module=module, config=config: module.train(key, config)  # noqa: E731
        for seeds in args.seeds:
            fn, keys = ((train, jax.random.key(0)) if seeds == 1 else
                        (jax.vmap(train), jax.random.split(jax.random.key(0), seeds)))
            for name, options in option_sets.items():
                if args.ir_sizes:
                    ir_sizes[f"{algo}_{seeds}_{name}"] = llvm_ir_sizes(fn, keys, options)
                    print(f"  {algo} x{seeds} {name:11s} {ir_sizes[f'{algo}_{seeds}_{name}']}", flush=True)
                    continue
                start = time.perf_counter()
                compiled = jax.jit(fn).lower(keys).compile(options or None)
                compile_s = time.perf_counter() - start
                programs[(algo, seeds, name)] = {"compiled": compiled, "keys": keys, "compile_s": compile_s}
                print(f"  {algo} x{seeds} {name:11s} compile {compile_s:6.2f} s", flush=True)
    if args.ir_sizes:
        _common.finish(provenance)
        _common.write_json(out, {"what": "optimised LLVM IR of every kernel of the program (bytes)",
                                 "option_sets": option_sets, "programs": ir_sizes,
                                 "provenance": provenance})
        print("wrote", out)
        return
    for program in programs.values():  # one untimed run each, which also gives the bits
        program["digest"] = digest(jax.block_until_ready(program["compiled"](program["keys"])))
        program["hlo"] = hashlib.sha256(re.sub(r", metadata=\{[^}]*\}", "",
                                               program["compiled"].as_text()).encode()).hexdigest()
        program["run_s"] = []
    for _ in range(args.repeats):
        for program in programs.values():
            start = time.perf_counter()
            jax.block_until_ready(program["compiled"](program["keys"]))
            program["run_s"].append(time.perf_counter() - start)
    _common.finish(provenance)

    rows = []
    for (algo, seeds, name), program in programs.items():
        median = statistics.median(program["run_s"])
        rows.append({"algo": algo, "seeds": seeds, "options": name, "compiler_options": option_sets[name],
                     "compile_s": program["compile_s"], "run_s": program["run_s"], "median_run_s": median,
                     "env_steps_per_s": seeds * steps[algo] / median, "digest": program["digest"],
                     "optimised_hlo_sha256": program["hlo"]})
    by = {(r["algo"], r["seeds"], r["options"]): r for r in rows}
    comparison = {}
    for algo in args.algos:
        for seeds in args.seeds:
            ours, default = by[(algo, seeds, "rljax")], by[(algo, seeds, "xla_default")]
            comparison[f"{algo}_{seeds}"] = {
                "compile_rljax_over_default": ours["compile_s"] / default["compile_s"],
                "run_rljax_over_default": ours["median_run_s"] / default["median_run_s"],
                "same_bits": ours["digest"] == default["digest"],
                "same_optimised_hlo": ours["optimised_hlo_sha256"] == default["optimised_hlo_sha256"],
            }
            print(f"{algo} x{seeds}: compile {default['compile_s']:.2f} -> {ours['compile_s']:.2f} s, "
                  f"run {default['median_run_s']:.2f} -> {ours['median_run_s']:.2f} s, "
                  f"same bits {comparison[f'{algo}_{seeds}']['same_bits']}, "
                  f"same HLO {comparison[f'{algo}_{seeds}']['same_optimised_hlo']}", flush=True)
    _common.write_json(out, {
        "what": __doc__.split("\n\n")[0], "rounds": args.repeats, "env_steps_per_seed": steps,
        "programs": rows, "comparison": comparison, "provenance": provenance})
    print("wrote", out)


if __name__ == "__main__":
    main()
