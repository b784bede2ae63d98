"""Where XLA:CPU's compile time goes, for rljax's PPO, DQN and REINFORCE and PureJaxRL's PPO.

Each program is the one benchmarks/compile_time.py times (`_common.lowered_train`: rljax's train jitted
with the config as an argument, as README calls it), compiled in a fresh process under
`jax.profiler.trace`; XLA's own trace events give the phases of the compile:
- `hlo_passes_s`: the HLO optimisation pipeline (before and after layout assignment);
- `emit_kernels_s`: building the thunk sequence, op by op, on the compiling thread;
- `llvm_codegen_s`: generating every kernel's machine code (`JitCompiler::Compile`, wall time),
  on XLA's codegen threads, one per core: each fusion through XLA's MLIR fusion emitter
  (`fusion_emitter_s`, summed over the threads), then LLVM;
- `total_xla_s`: the whole `PjRtCpuClient::Compile`.
From the optimised HLO: `fusions` (fusion instructions), `distinct_fusions` (fused computations
that differ once instruction names are dropped: XLA emits each distinct one once), and how many
of the distinct ones are random-number kernels (threefry's rounds: xor and shifts).
The programs alternate, `--repeats` rounds, medians. Writes results/probes/compile_anatomy.json.

`--variant` compiles the same programs with one thing changed, to see what it costs:
- `unrolled-threefry`: jax's unrolled threefry lowering (its rule for GPUs) instead of the rolled
  loop it uses on CPUs; in the worker process only, so for PureJaxRL's program too. Random bits
  are the same; only the program's structure changes;
- `dense-layers`: rljax's networks with a plain `x @ kernel + bias` in place of `networks.linear`
  (nn.Dense's computation: no per-output heads, no custom gradient);
- `no-divergence-guard`: PPO without its divergence rule (no finiteness check of the
  parameters, no selection of the previous state).
A variant is compiled beside the default in the same rounds and writes
results/probes/compile_anatomy_<variant>.json; `--seeds N` (N > 1) compiles N vmapped seeds and adds
`_N_seeds` to the file's name.

    python -m benchmarks.probes.compile_anatomy --purejaxrl /path/to/purejaxrl [--repeats 3] [--seeds 1]
        [--variant unrolled-threefry|dense-layers|no-divergence-guard]
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path

# XLA's trace event names (jaxlib 0.9) -> the phase they are summed into
PHASES = {
    "HLO passes through layout assignment": "hlo_passes_s",
    "HLO passes after layout assignment": "hlo_passes_s",
    "ThunkEmitter::EmitEntryComputation": "emit_kernels_s",
    "FusionCompiler::Compile": "fusion_emitter_s",
    "JitCompiler::Compile": "llvm_codegen_s",
    "PjRtCpuClient::Compile": "total_xla_s",
}


def _fused_computations(hlo: str) -> list[str]:
    """The bodies of the optimised module's fused computations, instruction names dropped."""
    bodies = []
    for block in hlo.split("\n\n"):
        header = re.match(r"%?([\w.\-]+) ", block.strip())
        if not header or "fused_computation" not in header.group(1):
            continue
        lines = block.strip().splitlines()[1:]
        bodies.append("\n".join(
            re.sub(r"%[\w.\-]+", "%", re.sub(r", metadata=\{.*?\}", "", line)).replace("ROOT ", "").strip()
            for line in lines))
    return bodies


def _is_random(body: str) -> bool:
    ops = set(re.findall(r"= \S+ ([a-z][\w-]*)\(", body))
    return "xor" in ops and ("shift-left" in ops or "shift-right-logical" in ops)


VARIANTS = ("default", "unrolled-threefry", "dense-layers", "no-divergence-guard")


def _apply_variant(variant: str) -> None:
    import jax.numpy as jnp

    if variant == "unrolled-threefry":
        from jax._src import prng
        from jax._src.interpreters import mlir

        mlir.register_lowering(prng.threefry2x32_p, prng._threefry2x32_lowering_rule, platform="cpu")
    elif variant == "dense-layers":
        from rljax.core import networks

        networks.linear = lambda x, kernel, bias: x @ kernel + bias
    elif variant == "no-divergence-guard":
        from rljax.algos import ppo

        ppo.all_finite = lambda *trees: jnp.array(True)
        ppo.guarded_update = lambda diverged, finite, new, old: (new, diverged)


def worker(program: str, seeds: int, purejaxrl: str | None, variant: str = "default") -> dict:
    import jax
    from jax._src.profiler import ProfileData  # reads the trace's XSpace (no public reader yet)

    from benchmarks._common import lowered_train

    _apply_variant(variant)
    os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
    lowered, lower_s = lowered_train(program, seeds, purejaxrl)  # the program compile_time.py times
    with tempfile.TemporaryDirectory() as folder:
        with jax.profiler.trace(folder):
            compiled = lowered.compile()
        profile = ProfileData.from_file(str(next(Path(folder).rglob("*.xplane.pb"))))
    phases: dict[str, float] = collections.Counter()
    codegen_tasks = 0
    for plane in profile.planes:
        for line in plane.lines:
            for event in line.events:
                if event.name in PHASES:
                    phases[PHASES[event.name]] += event.duration_ns * 1e-9
                if event.name == "FusionCompiler::Compile":
                    codegen_tasks += 1
    hlo = compiled.as_text()
    bodies = _fused_computations(hlo)
    distinct = set(bodies)
    return {
        "program": program,
        "seeds": seeds,
        "trace_lower_s": lower_s,
        **{name: phases.get(name, 0.0) for name in dict.fromkeys(PHASES.values())},
        "fusions": len(re.findall(r" fusion\(", hlo)),
        "fused_computations": len(bodies),
        "distinct_fusions": len(distinct),
        "distinct_random_fusions": sum(_is_random(body) for body in distinct),
        "fusion_emitter_calls": codegen_tasks,
    }


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.probes.compile_anatomy",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--purejaxrl", default=None, help="path to a PureJaxRL checkout")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--variant", choices=VARIANTS, default="default")
    parser.add_argument("--out", default=None,
                        help="default: results/probes/compile_anatomy[_VARIANT][_N_seeds].json")
    args = parser.parse_args()
    suffix = "" if args.variant == "default" else "_" + args.variant.replace("-", "_")
    suffix += "" if args.seeds == 1 else f"_{args.seeds}_seeds"
    from benchmarks import _common

    out = Path(args.out or _common.PROBE_RESULTS_DIR / f"compile_anatomy{suffix}.json")

    provenance = _common.provenance(args.purejaxrl)
    programs = ["ppo"] + (["purejaxrl_ppo"] if args.purejaxrl else []) + ["dqn", "reinforce"]
    variants = ["default"] + ([args.variant] if args.variant != "default" else [])
    # a variant is timed beside the default in the same rounds: the host drifts between runs
    cases = [(p, v) for p in programs for v in variants
             if v in ("default", "unrolled-threefry") or p != "purejaxrl_ppo"]
    samples: dict[tuple[str, str], list[dict]] = {case: [] for case in cases}
    for _ in range(args.repeats):
        for program, variant in cases:
            row = _common.run_worker(__spec__.name, [program, str(args.seeds), args.purejaxrl or "", variant],
                                     timeout=1200)
            samples[(program, variant)].append(row)
            print(f"{program} [{variant}]: XLA {row['total_xla_s']:.2f} s (HLO passes "
                  f"{row['hlo_passes_s']:.2f}, emitting {row['emit_kernels_s']:.2f}, LLVM "
                  f"{row['llvm_codegen_s']:.2f}); {row['fusions']} fusions, {row['distinct_fusions']} "
                  f"distinct ({row['distinct_random_fusions']} random-number)", flush=True)
    rows = []
    for (program, variant), runs in samples.items():
        timed = [k for k, v in runs[0].items() if k.endswith("_s")]
        rows.append({
            **{k: v for k, v in runs[0].items() if not k.endswith("_s")},
            "variant": variant,
            **{f"median_{k}": statistics.median(r[k] for r in runs) for k in timed},
            "samples_total_xla_s": [r["total_xla_s"] for r in runs],
        })
    result = {"provenance": provenance, "variant": args.variant, "programs": rows}
    by = {(r["program"], r["variant"]): r for r in rows}
    ratios = ("median_total_xla_s", "median_llvm_codegen_s", "fusions", "distinct_fusions")
    if args.purejaxrl:
        result["ppo_over_purejaxrl"] = {
            key: by[("ppo", "default")][key] / by[("purejaxrl_ppo", "default")][key] for key in ratios}
        print("rljax PPO / PureJaxRL's:", json.dumps(result["ppo_over_purejaxrl"]), flush=True)
    if args.variant != "default":
        result["variant_over_default"] = {
            program: {key: by[(program, args.variant)][key] / by[(program, "default")][key] for key in ratios}
            for program, variant in cases if variant == args.variant}
        print(f"{args.variant} / default:", json.dumps(result["variant_over_default"]), flush=True)
    _common.finish(provenance)
    _common.write_json(out, result)
    print(f"wrote {out}")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        program, seeds, purejaxrl, variant = sys.argv[2], int(sys.argv[3]), sys.argv[4] or None, sys.argv[5]
        print(json.dumps(worker(program, seeds, purejaxrl, variant)))
    else:
        main()
