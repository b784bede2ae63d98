"""The lecture's experiment (ppo_notes.md, Appendix B): REINFORCE, REINFORCE with a baseline
and PPO on CartPole-v1 and Acrobot-v1 at learning rates {0.01, 0.1, 1.0} x seeds, each
algorithm's grid one vmapped program; curves, a table and the notes' claims checked on the data.

Episodes in order. REINFORCE plays exactly `num_envs` complete episodes per update and records
each one's return (`metrics["episode_returns"]`), so its episode sequence is exact (within an
update, in env order). PPO's rollouts cut across episodes; its metrics give, per iteration, the
mean return of the episodes that ended in it. If PPO reports how many ended (a metric named in
`_PPO_COUNT_METRICS`) that count is used, otherwise it is estimated as
steps_per_iteration / mean episode length (the number of episode ends a window of that many
steps holds on average). Each of those episodes is given the iteration's mean return. So PPO's
"mean of the previous 20 episodes" is exact up to averaging within one iteration (512 steps).
"""

from __future__ import annotations

import functools
import json
import math
import os
import time
from typing import Any

import jax
import numpy as np

from rljax.core.config import to_dict
from rljax.runtime import engine
from rljax.runtime.engine import compile_grid  # noqa: F401 - lecture.compile_grid, as before
from rljax.tools import machine

LEARNING_RATES = (0.01, 0.1, 1.0)
ALGORITHMS = ("reinforce", "reinforce_baseline", "ppo")
LABELS = {"reinforce": "REINFORCE", "reinforce_baseline": "REINFORCE + baseline", "ppo": "PPO"}
ENVS = {
    "CartPole-v1": {"threshold": 475.0, "ppo_clip_eps": 0.2},
    "Acrobot-v1": {"threshold": -100.0, "ppo_clip_eps": 0.03},
}
WINDOW = 20  # the notes' curves: mean reward of the previous 20 episodes
_PPO_COUNT_METRICS = ("episodes_completed", "num_episodes", "episode_count", "completed_episodes")

# Step budgets per run (env-step slots for REINFORCE, env steps for PPO).
FULL_BUDGETS = {
    ("CartPole-v1", "reinforce"): 400_000,
    ("CartPole-v1", "ppo"): 200_000,
    ("Acrobot-v1", "reinforce"): 500_000,
    ("Acrobot-v1", "ppo"): 200_000,
}
# The quick run's budgets and seeds: the smallest at which every claim gets a verdict on most
# seeds (each side reaches its threshold in more than half the seeds at its best lr);
# benchmarks/quick_verdicts.py measures how often over many base seeds.
QUICK_BUDGETS = {
    ("CartPole-v1", "reinforce"): 150_000,
    ("CartPole-v1", "ppo"): 100_000,
    ("Acrobot-v1", "reinforce"): 200_000,
    ("Acrobot-v1", "ppo"): 200_000,
}
QUICK_SEEDS = 3


def make_config(algorithm: str, env_id: str, learning_rate: float, budget: int,
                reinforce_optimizer: str = "adam") -> tuple[Any, Any]:
    """(algorithm module, Config) for one cell of the grid."""
    if algorithm == "ppo":
        from rljax.algos import ppo

        return ppo, ppo.Config(
            env_id=env_id, total_timesteps=budget, learning_rate=learning_rate,
            clip_eps=ENVS[env_id]["ppo_clip_eps"],
        )
    from rljax.algos import reinforce

    # The notes' REINFORCE, whatever rljax's defaults (which add an entropy bonus and
    # bootstrap the cut) are.
    return reinforce, reinforce.Config(
        env_id=env_id, total_timesteps=budget, learning_rate=learning_rate,
        optimizer=reinforce_optimizer,
        baseline="value" if algorithm == "reinforce_baseline" else "none",
        **reinforce.EARLIER_DEFAULTS,
    )


def grid_cells(envs: tuple[str, ...], algorithms: tuple[str, ...], budgets: dict,
               reinforce_optimizer: str = "adam") -> list[tuple]:
    """(env_id, algorithm, module, configs over LEARNING_RATES) for each grid of the experiment;
    `budgets` maps (env_id, "reinforce" | "ppo") to steps per run."""
    cells = []
    for env_id in envs:
        for algorithm in algorithms:
            budget = budgets[(env_id, "ppo" if algorithm == "ppo" else "reinforce")]
            made = [make_config(algorithm, env_id, lr, budget, reinforce_optimizer)
                    for lr in LEARNING_RATES]
            cells.append((env_id, algorithm, made[0][0], [c for _, c in made]))
    return cells


def run_grid(module: Any, configs: list, key: jax.Array, num_seeds: int) -> tuple[dict, float, float]:
    """Train configs x seeds as ONE program; metrics [lrs, seeds, iterations, ...] as numpy,
    compile seconds, run seconds. Every learning rate sees the same seed keys."""
    (metrics, compile_s, run_s, _), = run_grids([(module, configs)], key, num_seeds)
    return metrics, compile_s, run_s


def _grid_store(module, configs, num_seeds, seed, cache_dir) -> tuple[str, str] | None:
    """(file stem, spec JSON) of a grid's stored result under `cache_dir`, or None without one."""
    if cache_dir is None:
        return None
    import hashlib

    spec = json.dumps({"module": module.__name__, "configs": [to_dict(c) for c in configs],
                       "num_seeds": num_seeds, "seed": seed}, sort_keys=True)
    return os.path.join(cache_dir, hashlib.sha256(spec.encode()).hexdigest()[:16]), spec


def _load_grid(store, log):
    """(metrics, compile_s, run_s) stored under `store`, or None if it is not there."""
    if store is None:
        return None
    name = store[0]
    if not (os.path.exists(name + ".npz") and os.path.exists(name + ".json")):
        return None
    with open(name + ".json") as f:
        info = json.load(f)
    with np.load(name + ".npz", allow_pickle=False) as data:
        metrics = {k: data[k] for k in data.files}
    log(f"reusing {name}.npz")
    return metrics, info["compile_s"], info["run_s"]


def _save_grid(store, metrics, compile_s, run_s) -> None:
    if store is None:
        return
    name, spec = store
    os.makedirs(os.path.dirname(name), exist_ok=True)
    np.savez(name + ".npz", **metrics)
    with open(name + ".json", "w") as f:
        json.dump({"spec": json.loads(spec), "compile_s": compile_s, "run_s": run_s}, f)


def run_grids(cells: list, key: jax.Array, num_seeds: int, seed: int = 0,
              cache_dir: str | None = None, log: Any = print, overlap: bool = False) -> list:
    """`run_grid` for every (module, configs) of `cells`, in order: (metrics, compile seconds,
    run seconds, whether it came from `cache_dir`) each. With `cache_dir` a grid's result is
    stored there and reused when the same configs, seeds and seed come again.

    With `overlap`, each program is dispatched as soon as it is compiled and not waited for:
    jax runs it asynchronously, so it runs on one core while the next one is traced and compiled
    on the other. Run seconds are from dispatch to results either way; overlapped, they overlap
    (and share the cores with) the next grids' compiles. Results do not depend on `overlap`.

    With several jax devices (a CPU split into one per core: `rljax.runtime.devices.use_cpu_cores`),
    each grid goes to the device with the fewest env steps queued so far, so grids run side by
    side, one per core; a grid's results do not depend on its device.
    """

    def finish(store, metrics, compile_s, start):
        metrics = jax.tree.map(np.asarray, jax.block_until_ready(metrics))
        result = (metrics, compile_s, time.perf_counter() - start)
        _save_grid(store, *result)
        return (*result, False)

    results: list = []
    devices = jax.local_devices()
    queued = [0] * len(devices)  # env steps per device, the grids' cost estimate
    for module, configs in cells:
        store = _grid_store(module, configs, num_seeds, seed, cache_dir)
        stored = _load_grid(store, log)
        if stored is not None:
            results.append((*stored, True))
            continue
        index = min(range(len(devices)), key=queued.__getitem__)
        queued[index] += sum(c.total_timesteps for c in configs)
        compiled, args, compile_s = engine.compile_grid(module, configs, key, num_seeds,
                                                        devices[index])
        start = time.perf_counter()
        metrics = compiled(*args)  # asynchronous: returns before the run ends
        pending = functools.partial(finish, store, metrics, compile_s, start)
        results.append(pending if overlap else pending())
    return [r() if callable(r) else r for r in results]


def episode_sequences(algorithm: str, metrics: dict, config: Any) -> list[list[tuple]]:
    """Per lr, per seed: (returns float[E], env steps at each episode's update int[E])."""
    out = []
    num_lrs, num_seeds = metrics["env_steps"].shape[:2]
    for i in range(num_lrs):
        row = []
        for s in range(num_seeds):
            steps = metrics["env_steps"][i, s]
            if algorithm != "ppo":
                per_env = metrics["episode_returns"][i, s]  # [iterations, num_envs]
                returns = per_env.reshape(-1)
                at = np.repeat(steps, per_env.shape[1])
            else:
                counts = _ppo_episode_counts(metrics, i, s, config)
                ends = np.floor(np.cumsum(counts) + 1e-9).astype(int)
                per_iter = np.diff(np.concatenate([[0], ends]))
                returns = np.repeat(metrics["episode_return"][i, s], per_iter)
                at = np.repeat(steps, per_iter)
            row.append((returns.astype(float), at.astype(np.int64)))
        out.append(row)
    return out


def _ppo_episode_counts(metrics: dict, i: int, s: int, config: Any) -> np.ndarray:
    for name in _PPO_COUNT_METRICS:
        if name in metrics:
            return metrics[name][i, s].astype(float)
    lengths = np.maximum(metrics["episode_length"][i, s], 1.0)
    counts = config.steps_per_iteration / lengths
    # before the first episode ends the metric holds its initial value: nothing ended yet
    ended = np.cumsum(metrics["episode_length"][i, s] > 0) > 0
    return np.where(ended, counts, 0.0)


def running_mean(returns: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """Mean of the previous `window` episodes at each episode (fewer at the start)."""
    cumulative = np.concatenate([[0.0], np.cumsum(returns)])
    idx = np.arange(1, len(returns) + 1)
    lo = np.maximum(idx - window, 0)
    return (cumulative[idx] - cumulative[lo]) / (idx - lo)


def first_crossing(curve: np.ndarray, threshold: float, window: int = WINDOW) -> int | None:
    """1-based episode at which the previous-`window` mean first reaches `threshold`."""
    hits = np.nonzero(curve[window - 1:] >= threshold)[0]
    return int(hits[0] + window) if len(hits) else None


def summarise(algorithm: str, env_id: str, lr: float, seqs: list[tuple], metrics_lr: dict) -> dict:
    """Per-(algorithm, env, lr) numbers over seeds."""
    threshold = ENVS[env_id]["threshold"]
    episodes, steps, finals, curves = [], [], [], []
    episodes_seen, steps_seen = [], []
    for returns, at in seqs:
        curve = running_mean(returns)
        curves.append(curve)
        hit = first_crossing(curve, threshold)
        episodes.append(hit)
        steps.append(int(at[hit - 1]) if hit is not None else None)
        finals.append(float(curve[-1]) if len(curve) else float("nan"))
        # a seed that never reached would have needed more than it was given
        episodes_seen.append(hit if hit is not None else len(returns) + 1)
        steps_seen.append(int(at[hit - 1]) if hit is not None else (int(at[-1]) + 1 if len(at) else 1))
    diverged = metrics_lr["diverged"][:, -1]
    reached = [e for e in episodes if e is not None]
    entropy = metrics_lr["entropy"][:, -1] if "entropy" in metrics_lr else None
    return {
        "algorithm": algorithm,
        "env_id": env_id,
        "learning_rate": lr,
        "threshold": threshold,
        "episodes_to_threshold": episodes,
        "steps_to_threshold": steps,
        "seeds_reached": len(reached),
        "median_episodes_to_threshold": _median(episodes),
        "median_steps_to_threshold": _median(steps),
        # lower bounds of those medians, defined even when few seeds reached: a seed that never
        # did counts as reaching just after its budget (right-censored)
        "median_episodes_to_threshold_at_least": float(np.median(episodes_seen)),
        "median_steps_to_threshold_at_least": float(np.median(steps_seen)),
        "final_return": finals,
        "mean_final_return": float(np.nanmean(finals)),
        "diverged": [bool(d) for d in diverged],
        "num_diverged": int(np.sum(diverged)),
        "final_entropy": None if entropy is None else [float(e) for e in entropy],
        "total_episodes": [int(len(c)) for c in curves],
        "curve": _band(curves),
    }


def _median(values: list) -> float | None:
    """Median over seeds counting a seed that never reached as +inf.

    So it is a number only when MORE than half the seeds reached (with an even count, exactly
    half puts +inf among the two middle values), and None otherwise.
    """
    arr = np.array([math.inf if v is None else v for v in values], float)
    med = float(np.median(arr))
    return None if math.isinf(med) else med


def _band(curves: list[np.ndarray], points: int = 200) -> dict:
    """Mean and 95% CI (normal approx. over seeds) of the curves on a common episode grid
    (up to the fewest episodes any seed played)."""
    length = min(len(c) for c in curves)
    if length == 0:
        return {"episodes": [], "mean": [], "lo": [], "hi": []}
    grid = np.unique(np.linspace(1, length, min(points, length)).astype(int))
    values = np.stack([c[grid - 1] for c in curves])
    mean = values.mean(0)
    half = 1.96 * values.std(0, ddof=1) / np.sqrt(len(curves)) if len(curves) > 1 else 0 * mean
    return {"episodes": grid.tolist(), "mean": mean.tolist(), "lo": (mean - half).tolist(),
            "hi": (mean + half).tolist()}


def summarise_grid(algorithm: str, env_id: str, configs: list, metrics: dict) -> list[dict]:
    """`summarise` for each learning rate of one grid (metrics [lrs, seeds, iterations, ...])."""
    seqs = episode_sequences(algorithm, metrics, configs[0])
    cells = []
    for i, lr in enumerate(LEARNING_RATES):
        cell = summarise(algorithm, env_id, lr, seqs[i], {k: v[i] for k, v in metrics.items()})
        cell["config"] = to_dict(configs[i])
        cells.append(cell)
    return cells


def _best(cells: list[dict], key: str) -> dict | None:
    """The lr whose median `key` is smallest among those where more than half the seeds
    reached (the others' median is None)."""
    ok = [c for c in cells if c[key] is not None]
    return min(ok, key=lambda c: c[key]) if ok else None


def _censored_verdict(ppo: dict | None, ref: dict | None, ppo_cells: list, ref_cells: list,
                      key: str, claimed: float, ref_label: str) -> tuple[str, dict | None]:
    """The ratio claim when one side never reached the threshold in more than half the seeds.

    That side's median is right-censored: at every lr it is at least its `..._at_least` bound
    (its seeds that never reached count as reaching just after their budget), so its best lr's
    median is at least the smallest bound. That bounds the ratio PPO / REINFORCE from one side,
    which decides the claim whenever the whole bounded range gets one verdict:
    REINFORCE censored: ratio <= upper; upper <= 2 x claimed -> held (as strong as claimed or
    stronger; below claimed / 2 -> stronger than claimed); upper < 0.8 -> held in direction
    (every ratio it allows is one of the "held" verdicts). PPO censored: ratio >= lower;
    lower > 2 x claimed -> did not hold as claimed (>= 0.8: did not hold at all). Else undecided.
    Returns (verdict, {"upper" or "lower": bound} or None).
    """
    def at_least(cells):
        return min(c[key + "_at_least"] for c in cells)

    censored = "PPO" if ppo is None else ref_label
    why = (f"{censored} did not reach the threshold in more than half the seeds at any lr, so "
           "its median is known only to exceed its budget")
    if ppo is not None:
        upper = ppo[key] / at_least(ref_cells)
        if upper < claimed / 2:
            return f"held in direction, stronger than claimed (ratio below {upper:.3g}; {why})", {"upper": upper}
        if upper <= claimed * 2:
            return f"held (ratio at most {upper:.3g}; {why})", {"upper": upper}
        if upper < 0.8:  # every ratio below it is held in direction, as strong as claimed or not
            return (f"held in direction, as strong as claimed or weaker (ratio at most "
                    f"{upper:.3g}; {why})"), {"upper": upper}
        return f"undecided: the ratio is at most {upper:.3g}, which allows any verdict ({why})", {"upper": upper}
    if ref is not None:
        lower = at_least(ppo_cells) / ref[key]
        if lower >= 0.8:
            return f"did not hold (ratio at least {lower:.3g}; {why})", {"lower": lower}
        if lower > claimed * 2:
            return (f"did not hold as claimed: weaker than claimed, if at all (ratio at least "
                    f"{lower:.3g}; {why})"), {"lower": lower}
        return f"undecided: the ratio is at least {lower:.3g}, which allows any verdict ({why})", {"lower": lower}
    return ("undecided: neither PPO nor " + ref_label + " reached the threshold in more than half "
            "the seeds at any lr"), None


def claims(summary: dict) -> list[dict]:
    """The notes' claims, each with the numbers behind it and whether it held here."""
    def cells(env_id, algorithm):
        return [c for c in summary[env_id] if c["algorithm"] == algorithm]

    out = []

    def ratio_claim(env_id, key, claimed, text):
        if env_id not in summary:
            return
        ppo = _best(cells(env_id, "ppo"), key)
        for algorithm in ("reinforce", "reinforce_baseline"):
            ref = _best(cells(env_id, algorithm), key)
            if not cells(env_id, "ppo") or not cells(env_id, algorithm):
                continue
            bound = None
            if ppo is None or ref is None:
                verdict, bound = _censored_verdict(
                    ppo, ref, cells(env_id, "ppo"), cells(env_id, algorithm), key, claimed,
                    LABELS[algorithm])
                ratio = None
            else:
                ratio = ppo[key] / ref[key]
                if claimed / 2 <= ratio <= claimed * 2:
                    verdict = "held"
                elif ratio < claimed / 2:
                    verdict = "held in direction, stronger than claimed"
                elif ratio < 0.8:
                    verdict = "held in direction, weaker than claimed"
                else:
                    verdict = "did not hold"
            out.append({
                "claim": text + f" (vs {LABELS[algorithm]})",
                "env_id": env_id,
                "claimed_ratio": claimed,
                "measured_ratio": ratio,
                "ratio_bound": bound,
                "ppo_best": None if ppo is None else {"lr": ppo["learning_rate"], key: ppo[key]},
                "reinforce_best": None if ref is None else {"lr": ref["learning_rate"], key: ref[key]},
                "verdict": verdict,
            })

    ratio_claim("CartPole-v1", "median_episodes_to_threshold", 1 / 6,
                "CartPole: PPO reaches 475 in about 1/6 of REINFORCE's episodes")
    ratio_claim("Acrobot-v1", "median_steps_to_threshold", 1 / 12,
                "Acrobot: PPO (eps 0.03) reaches -100 in about 1/12 of REINFORCE's env steps")
    aggressive = [c for env in summary for c in summary[env]
                  if c["algorithm"] != "ppo" and c["learning_rate"] == max(LEARNING_RATES)]
    if aggressive:
        runs = sum(len(c["diverged"]) for c in aggressive)
        nonfinite = sum(c["num_diverged"] for c in aggressive)
        failed = sum(len(c["diverged"]) - c["seeds_reached"] for c in aggressive)
        acro = [c for c in aggressive if c["env_id"] == "Acrobot-v1"]
        acro_failed = sum(len(c["diverged"]) - c["seeds_reached"] for c in acro)
        acro_runs = sum(len(c["diverged"]) for c in acro)
        verdict = (
            f"failure held on Acrobot ({acro_failed}/{acro_runs} runs never reached -100)"
            if acro_runs and acro_failed * 2 >= acro_runs
            else f"did not hold on Acrobot ({acro_failed}/{acro_runs} runs failed)"
        )
        verdict += (
            f"; numerical divergence (non-finite) in {nonfinite}/{runs} REINFORCE runs at "
            f"lr {max(LEARNING_RATES)}"
            + (" (the notes' overflow did not occur: log-softmax is stable, so the policy "
               "saturates instead)" if nonfinite == 0 else ", each flagged and isolated")
        )
        out.append({
            "claim": "Aggressive REINFORCE (lr 1.0) fails; in the notes it overflowed on Acrobot",
            "runs": runs, "nonfinite": nonfinite, "failed_to_reach_threshold": failed,
            "verdict": verdict,
        })
    if "CartPole-v1" in summary:
        cp = [c for c in cells("CartPole-v1", "reinforce") if c["learning_rate"] >= 0.1]
        reached = sum(c["seeds_reached"] for c in cp)
        runs = sum(len(c["diverged"]) for c in cp)
        out.append({
            "claim": "CartPole: plain REINFORCE with an aggressive lr (0.1, 1.0) still finds "
                     "the optimum",
            "reached": reached, "runs": runs,
            "verdict": "held" if runs and reached * 2 >= runs else
                       f"did not hold ({reached}/{runs} runs reached 475)",
        })
    return out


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
            for c in (c for c in cells if c["algorithm"] == algorithm):
                band = c["curve"]
                label = f"lr {c['learning_rate']:g}"
                if algorithm == "ppo":
                    label += f" (clip eps {ENVS[env_id]['ppo_clip_eps']:g})"
                line, = ax.plot(band["episodes"], band["mean"], label=label)
                ax.fill_between(band["episodes"], band["lo"], band["hi"], alpha=0.2,
                                color=line.get_color())
            ax.axhline(ENVS[env_id]["threshold"], color="grey", ls="--", lw=0.8)
            ax.set_title(f"{LABELS[algorithm]}, {env_id}")
            ax.set_xscale("log")  # a failing run plays many short episodes; log keeps all visible
            ax.set_xlabel("episode (log scale)")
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
        "episode_order_note": __doc__.split("\n\n")[1].replace("\n", " "),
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
