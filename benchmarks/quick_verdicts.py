"""How often `rljax reproduce --quick` decides each of the notes' claims, over many base seeds.

The quick run trains QUICK_SEEDS seeds per cell at QUICK_BUDGETS. This trains GROUPS x QUICK_SEEDS
seeds per cell in one program per (env, algorithm), cuts them into GROUPS disjoint groups of
QUICK_SEEDS, and gives every group the quick run's verdicts (rljax.tools.lecture.claims): a group is
a quick run with other seed keys. Writes results/quick_verdicts.json: per claim, every group's
verdict and how many groups decided it (a verdict other than "undecided").

    python -m benchmarks.quick_verdicts [--groups 8] [--seed 1]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax

from benchmarks._common import RESULTS_DIR, write_json
from rljax.tools import lecture as experiment
from rljax.tools import machine


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.quick_verdicts", description=__doc__.split("\n\n")[0])
    parser.add_argument("--groups", type=int, default=8)
    parser.add_argument("--seed", type=int, default=1, help="base key (the quick run uses 0)")
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "quick_verdicts.json")
    args = parser.parse_args()
    provenance = machine.provenance()
    per_group = experiment.QUICK_SEEDS
    num_seeds = args.groups * per_group
    start = time.perf_counter()
    grids = {}
    for env_id, algorithm, module, configs in experiment.grid_cells(
            tuple(experiment.ENVS), experiment.ALGORITHMS, experiment.QUICK_BUDGETS):
        metrics, compile_s, run_s = experiment.run_grid(
            module, configs, jax.random.key(args.seed), num_seeds)
        print(f"{env_id} {algorithm}: compile {compile_s:.0f} s, run {run_s:.0f} s", flush=True)
        grids[(env_id, algorithm)] = (configs, metrics)
    groups = []
    for g in range(args.groups):
        members = slice(g * per_group, (g + 1) * per_group)
        summary = {}
        for (env_id, algorithm), (configs, metrics) in grids.items():
            part = {k: v[:, members] for k, v in metrics.items()}
            summary.setdefault(env_id, []).extend(
                experiment.summarise_grid(algorithm, env_id, configs, part))
        judged = experiment.claims(summary)
        groups.append([c["verdict"] for c in judged])
        claim_names = [c["claim"] for c in judged]
    per_claim = []
    for i, name in enumerate(claim_names):
        verdicts = [group[i] for group in groups]
        decided = sum(not v.startswith("undecided") for v in verdicts)
        per_claim.append({"claim": name, "decided_groups": decided, "groups": len(groups),
                          "verdicts": verdicts})
        print(f"{decided}/{len(groups)} decided: {name}")
        for v in verdicts:
            print("    ", v[:110])
    write_json(args.out, {
        "what": "verdicts of the quick run's claims for disjoint groups of seeds",
        "seeds_per_group": per_group, "groups": args.groups, "base_seed": args.seed,
        "budgets": {f"{e}/{a}": b for (e, a), b in experiment.QUICK_BUDGETS.items()},
        "claims": per_claim,
        "all_decided_groups": sum(all(not v.startswith("undecided") for v in g) for g in groups),
        "wall_s": time.perf_counter() - start,
        "provenance": machine.finish(provenance),
    })
    print("wrote", args.out)


if __name__ == "__main__":
    main()
