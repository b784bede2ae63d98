"""The experiment's numbers and claims: each run's episodes in order, the running mean and where
it first reaches the threshold, the per-cell summary over seeds, and the notes' claims with
their verdicts.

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

import math
from typing import Any

import numpy as np

from rljax.core.config import to_dict
from rljax.tools.lecture.grids import ENVS, LABELS, LEARNING_RATES

WINDOW = 20  # the notes' curves: mean reward of the previous 20 episodes
_PPO_COUNT_METRICS = ("episodes_completed", "num_episodes", "episode_count", "completed_episodes")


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
