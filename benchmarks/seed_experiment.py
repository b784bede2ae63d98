"""The lecture's experiment as one command: REINFORCE, REINFORCE + baseline and PPO on
CartPole-v1 and Acrobot-v1, learning rates {0.01, 0.1, 1.0} x 8 seeds, each algorithm's grid one
vmapped program. Writes results/seed_experiment.json and results/seed_experiment_<env>.png and
prints the table and the notes' claims with verdicts. The library side is rljax/tools/lecture.py.

    python -m benchmarks.seed_experiment            # the full grid
    python -m benchmarks.seed_experiment --quick    # 3 seeds, small budgets (rljax reproduce --quick)
    python -m benchmarks.seed_experiment --reverdict  # today's verdict rules on the stored runs

`--reverdict` trains nothing: it applies rljax.tools.lecture.claims (the verdict rules as they are
now) to the summary stored in OUT_DIR/seed_experiment.json and rewrites its claims and report,
recording that it did.
"""

from __future__ import annotations

import argparse
import os

from rljax.tools import lecture as experiment


def reverdict(path: str) -> None:
    """Rewrite the claims and report of a stored experiment with today's verdict rules."""
    import datetime
    import json
    import subprocess

    with open(path) as f:
        results = json.load(f)  # its provenance block stays as it is: nothing is rerun
    before = [c["verdict"] for c in results["claims"]]
    results["claims"] = experiment.claims(results["summary"])
    results["markdown"] = experiment.report_markdown(results)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=os.path.dirname(os.path.abspath(__file__))).stdout.strip()
    results.setdefault("verdicts_recomputed", []).append({
        "date": datetime.date.today().isoformat(), "rules_at_commit": commit,
        "changed": [{"claim": c["claim"], "before": b, "after": c["verdict"]}
                    for c, b in zip(results["claims"], before) if c["verdict"] != b],
    })
    with open(path, "w") as f:
        json.dump(results, f, indent=1)
    for change in results["verdicts_recomputed"][-1]["changed"]:
        print(f"{change['claim']}:\n  before: {change['before']}\n  after:  {change['after']}")
    print("rewrote", path)


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.seed_experiment", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="3 seeds, small budgets")
    parser.add_argument("--seeds", type=int, default=None, help="seeds per cell (8; quick: 3)")
    parser.add_argument("--reverdict", action="store_true",
                        help="recompute the verdicts of the stored seed_experiment.json")
    parser.add_argument("--out-dir", default="results")
    parser.add_argument("--envs", nargs="+", default=list(experiment.ENVS))
    parser.add_argument("--algorithms", nargs="+", default=list(experiment.ALGORITHMS),
                        choices=experiment.ALGORITHMS)
    parser.add_argument("--reinforce-optimizer", default="adam", choices=("adam", "sgd"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cache-dir", default=None,
                        help="store each algorithm's grid here and reuse it on a rerun")
    for env_id in experiment.ENVS:
        short = env_id.split("-")[0].lower()
        for algo in ("reinforce", "ppo"):
            parser.add_argument(
                f"--{short}-{algo}-steps", type=int, default=None,
                help=f"steps per {algo} run on {env_id} (full: "
                     f"{experiment.FULL_BUDGETS[(env_id, algo)]:,}, quick: "
                     f"{experiment.QUICK_BUDGETS[(env_id, algo)]:,})",
            )
    args = parser.parse_args()
    if args.reverdict:
        reverdict(os.path.join(args.out_dir, "seed_experiment.json"))
        return
    budgets = {}
    for env_id in experiment.ENVS:
        short = env_id.split("-")[0].lower()
        for algo in ("reinforce", "ppo"):
            value = getattr(args, f"{short}_{algo}_steps")
            if value is not None:
                budgets[(env_id, algo)] = value
    results = experiment.run_experiment(
        quick=args.quick, out_dir=args.out_dir, num_seeds=args.seeds, envs=tuple(args.envs),
        algorithms=tuple(args.algorithms), budgets=budgets, seed=args.seed,
        reinforce_optimizer=args.reinforce_optimizer, cache_dir=args.cache_dir,
    )
    print()
    print(results["markdown"])
    print("\nwrote", os.path.join(args.out_dir, "seed_experiment.json"), *results["figures"])


if __name__ == "__main__":
    main()
