"""`rljax reproduce`: the lecture's REINFORCE-vs-PPO experiment with figures and a report.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from rljax.cli.options import UsageError, options_only, parse


def command_reproduce(args: list[str]) -> int:
    """`rljax reproduce [--quick]`: the experiment's report, JSON and figures in a folder; the exit status."""
    from rljax.tools import lecture as experiment

    values = parse(
        options_only("Reproduce", {
            "quick": (bool, False, "3 seeds and small budgets, chosen so that every claim gets a verdict"),
            "out": (str, "reproduce", "folder for the figures, JSON and report.md"),
            "overwrite": (bool, False, "replace an existing folder"),
        }),
        args, "rljax reproduce",
    )
    out = Path(values.out)
    if out.exists() and any(out.iterdir()) and not values.overwrite:
        raise UsageError(f"{out} exists; pass --overwrite to replace it")
    if out.exists() and values.overwrite:
        shutil.rmtree(out)
    result = experiment.run_experiment(quick=values.quick, out_dir=str(out))
    report = out / "report.md"
    report.write_text(result["markdown"])
    print(result["markdown"])
    print(f"written to {out}: report.md, seed_experiment.json, " + ", ".join(
        os.path.basename(p) for p in result.get("figures", [])))
    return 0
