"""The experiment end to end (`run_experiment`): its grids, the summary and claims, the table,
the report and one figure per environment.
"""

from __future__ import annotations

import json
import math
import os
import time
from typing import Any

import jax
import numpy as np

from rljax.tools import machine
from rljax.tools.lecture import verdicts
from rljax.tools.lecture.grids import (ALGORITHMS, ENVS, FULL_BUDGETS, LABELS, LEARNING_RATES,
                                       QUICK_BUDGETS, QUICK_SEEDS, grid_cells, run_grids)
from rljax.tools.lecture.verdicts import WINDOW, claims, summarise_grid


def _fmt(x: Any, digits: int = 0) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and math.isnan(x):
        return "nan"
    return f"{x:,.{digits}f}"


def table_markdown(summary: dict) -> str:
    """The table: episodes / env steps to threshold (median over seeds, seeds that reached),
    final previous-20 mean, diverged runs."""
    lines = [
        "| env | algorithm | lr | reached | median episodes to threshold | median env steps "
        "to threshold | final return (prev. 20, mean over seeds) | diverged |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for env_id, cells in summary.items():
        for c in cells:
            lines.append(
                f"| {env_id} | {LABELS[c['algorithm']]} | {c['learning_rate']:g} | "
                f"{c['seeds_reached']}/{len(c['diverged'])} | "
                f"{_fmt(c['median_episodes_to_threshold'])} | "
                f"{_fmt(c['median_steps_to_threshold'])} | {_fmt(c['mean_final_return'], 1)} | "
                f"{c['num_diverged']}/{len(c['diverged'])} |"
            )
    return "\n".join(lines)


def report_markdown(results: dict) -> str:
    """The whole report: setup, table, claims with verdicts, wall time."""
    lines = [
        "Thresholds: CartPole-v1 475, Acrobot-v1 -100, on the mean return of the previous "
        f"{WINDOW} training episodes. {results['num_seeds']} seeds per cell; budgets per run "
        "(REINFORCE: env-step slots, PPO: env steps): "
        + ", ".join(f"{k}: {v:,}" for k, v in results["budgets"].items()) + ".",
        "",
        table_markdown(results["summary"]),
        "",
    ]
    if results.get("quick"):
        full = ", ".join(f"{e}/{a}: {b:,}" for (e, a), b in FULL_BUDGETS.items())
        lines += [
            f"This is the quick run: {results['num_seeds']} seeds per cell instead of 8, and "
            f"smaller budgets than the full grid's ({full}). A median needs more than half the "
            "seeds to reach the threshold, so each verdict rests on a few runs and can differ "
            "from the full grid's (`rljax reproduce`, results/seed_experiment.json).",
            "",
        ]
    lines += [
        "Claims of the notes, checked on these runs:",
        "",
    ]
    for c in results["claims"]:
        extra = ""
        if c.get("measured_ratio") is not None:
            extra = f" measured ratio {c['measured_ratio']:.3f} (claimed {c['claimed_ratio']:.3f});"
        lines.append(f"- {c['claim']}:{extra} **{c['verdict']}**")
    if results.get("overlap"):
        timing = (f"Time of the whole grid: {results['grid_s']:.0f} s on {results['machine']} "
                  f"(compiling {results['compile_s']:.0f} s on one thread; each grid ran while the "
                  "next compiled, so their run times overlap"
                  + (f"; grids ran side by side on {results['devices']} devices"
                     if results.get("devices", 1) > 1 else "") + ")")
    else:
        timing = (f"Time of the whole grid: {results['grid_s']:.0f} s "
                  f"(compile {results['compile_s']:.0f} s, run {results['run_s']:.0f} s) on "
                  f"{results['machine']}; this invocation took {results['wall_s']:.0f} s")
    lines += ["", timing + (" (some grids reused from the cache)." if results["reused"] else ".")]
    return "\n".join(lines)


def plot(results: dict, sequences_summary: dict, out_dir: str) -> list[str]:
    """One PNG per env: a panel per algorithm, a line per lr with its CI band over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for env_id, cells in sequences_summary.items():
        fig, axes = plt.subplots(1, len(ALGORITHMS), figsize=(15, 4), sharey=True)
        for ax, algorithm in zip(axes, ALGORITHMS):
            plotted = False
            for c in (c for c in cells if c["algorithm"] == algorithm):
                band = c["curve"]
                plotted = plotted or bool(len(band["episodes"]))
                label = f"lr {c['learning_rate']:g}"
                if algorithm == "ppo":
                    label += f" (clip eps {ENVS[env_id]['ppo_clip_eps']:g})"
                line, = ax.plot(band["episodes"], band["mean"], label=label)
                ax.fill_between(band["episodes"], band["lo"], band["hi"], alpha=0.2,
                                color=line.get_color())
            ax.axhline(ENVS[env_id]["threshold"], color="grey", ls="--", lw=0.8)
            ax.set_title(f"{LABELS[algorithm]}, {env_id}")
            if plotted:  # a failing run plays many short episodes; log keeps all visible
                ax.set_xscale("log")
            # (a run too short for one window of episodes has no curve: a log axis has no range)
            ax.set_xlabel("episode (log scale)" if plotted else "episode")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=8)
        axes[0].set_ylabel(f"mean reward of the previous {WINDOW} episodes")
        fig.suptitle(f"{env_id}: mean and 95% CI over {results['num_seeds']} seeds")
        fig.tight_layout()
        path = os.path.join(out_dir, f"seed_experiment_{env_id}.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def run_experiment(
    quick: bool = False,
    out_dir: str = "results",
    num_seeds: int | None = None,
    envs: tuple[str, ...] = tuple(ENVS),
    algorithms: tuple[str, ...] = ALGORITHMS,
    budgets: dict | None = None,
    seed: int = 0,
    reinforce_optimizer: str = "adam",
    log: Any = print,
    cache_dir: str | None = None,
    overlap: bool | None = None,
) -> dict:
    """Run the grid, write `seed_experiment.json` and one figure per env under `out_dir`.

    `budgets` maps (env_id, "reinforce" | "ppo") to steps per run (REINFORCE's budget is shared
    by both variants). With `cache_dir`, each algorithm's grid is stored there (npz + json,
    no pickle) and reused when the same configs, seeds and seed come again. `overlap` (default:
    on for the quick run) dispatches each grid as soon as it is compiled, so it runs while the
    next compiles (`run_grids`); results are the same either way, only the timing
    differs. Returns the results dict, with "markdown" the report text.
    """
    num_seeds = num_seeds or (QUICK_SEEDS if quick else 8)
    overlap = quick if overlap is None else overlap
    budgets = {**(QUICK_BUDGETS if quick else FULL_BUDGETS), **(budgets or {})}
    os.makedirs(out_dir, exist_ok=True)
    provenance = machine.provenance()
    key = jax.random.key(seed)
    summary, timings, reused = {}, {}, False
    start = time.perf_counter()
    cells = grid_cells(envs, algorithms, budgets, reinforce_optimizer)
    grids = run_grids([(m, c) for _, _, m, c in cells], key, num_seeds, seed, cache_dir, log,
                      overlap)
    for (env_id, algorithm, module, configs), grid in zip(cells, grids):
        metrics, compile_s, run_s, from_cache = grid
        reused = reused or from_cache
        real = metrics["env_steps"][..., -1]
        timings[f"{env_id}/{algorithm}"] = {
            "compile_s": compile_s, "run_s": run_s,
            "env_steps_per_s": float(real.sum() / run_s),
        }
        log(f"{env_id} {LABELS[algorithm]}: compile {compile_s:.0f} s, run {run_s:.0f} s, "
            f"{real.sum() / run_s:,.0f} real env steps/s over {real.size} runs")
        summary.setdefault(env_id, []).extend(summarise_grid(algorithm, env_id, configs, metrics))
    wall = time.perf_counter() - start
    results = {
        "quick": quick,
        "num_seeds": num_seeds,
        "learning_rates": list(LEARNING_RATES),
        "budgets": {f"{e}/{a}": b for (e, a), b in budgets.items() if e in envs},
        "reinforce_optimizer": reinforce_optimizer,
        "window": WINDOW,
        "summary": summary,
        "timings": timings,
        "wall_s": wall,
        "compile_s": sum(t["compile_s"] for t in timings.values()),
        "run_s": sum(t["run_s"] for t in timings.values()),
        # overlapped grids: compile and run times overlap, so the grid's time is the wall time
        "grid_s": wall if overlap else sum(t["compile_s"] + t["run_s"] for t in timings.values()),
        "overlap": overlap,
        "devices": jax.local_device_count(),
        "reused": reused,
        "machine": f"{provenance['cpu']} ({provenance['cores']} cores, "
                   f"{jax.devices()[0].platform}), jax {jax.__version__}",
        "provenance": machine.finish(provenance),
        "episode_order_note": verdicts.__doc__.split("\n\n")[1].replace("\n", " "),
    }
    results["claims"] = claims(summary)
    results["figures"] = plot(results, summary, out_dir)
    results["markdown"] = report_markdown(results)
    with open(os.path.join(out_dir, "seed_experiment.json"), "w") as f:
        json.dump(results, f, indent=1, default=_json_default)
    return results


def _json_default(x: Any) -> Any:
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(type(x))
