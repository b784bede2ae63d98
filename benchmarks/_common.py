"""Small pieces every benchmark shares: robust statistics, provenance, timing, JSON output."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from benchmarks import _provenance as records
from rljax.core import stats

RESULTS_DIR = Path(__file__).resolve().parent.parent / "results"
PROBE_RESULTS_DIR = RESULTS_DIR / "probes"
"""Where the probes (benchmarks/probes/: one-off measurements behind a finding) write."""


def iqm(values: np.ndarray) -> float:
    """Interquartile mean of all entries (rljax.core.stats.iqm, rliable's definition)."""
    return stats.iqm(values)


def bootstrap_band(
    curves: np.ndarray, num_resamples: int = 2_000, confidence: float = 0.95, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Pointwise bootstrap CI of the mean over axis 0 of `curves` [runs, points]."""
    _, low, high = stats.bootstrap_ci(curves, confidence, num_resamples, seed)
    return low, high


def summarize(values: np.ndarray) -> dict[str, Any]:
    """Mean, min, max, IQM and bootstrap 95% CIs of the mean and the IQM of per-run scores."""
    values = np.asarray(values, dtype=np.float64).ravel()
    _, mean_low, mean_high = stats.bootstrap_ci(values, num_resamples=10_000)
    score, iqm_low, iqm_high = stats.iqm_ci(values, num_resamples=10_000)
    return {
        "mean": float(values.mean()),
        "min": float(values.min()),
        "max": float(values.max()),
        "iqm": score,
        "mean_ci95": (float(mean_low), float(mean_high)),
        "iqm_ci95": (iqm_low, iqm_high),
        "per_run": values.tolist(),
    }


def provenance(purejaxrl: str | None = None) -> dict[str, Any]:
    """The results file's provenance block (benchmarks/_provenance.py), taken before the work.

    `purejaxrl`: the checkout path given on the command line, if any; it is recorded as
    PureJaxRL's repository and commit, never as the path. Call `finish(block)` after the work.
    """
    peers = {} if purejaxrl is None else {"purejaxrl": (purejaxrl, records.PUREJAXRL_REPOSITORY)}
    return records.provenance(peers=peers)


finish = records.finish


def config_fields(items: Sequence[str]) -> dict[str, Any]:
    """`field=value` strings (a probe's `--set`) as {field: value}, each value a Python literal."""
    import ast

    return {field: ast.literal_eval(value) for field, value in (item.split("=", 1) for item in items)}


def usable_cores() -> int:
    """How many cores this process may run on (its affinity where the OS has one: `taskset`)."""
    if hasattr(os, "sched_getaffinity"):  # Linux
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    """(fn(), wall seconds) with every output array ready."""
    import jax

    start = time.perf_counter()
    out = jax.block_until_ready(fn())
    return out, time.perf_counter() - start


def compile_for_seeds(functions: dict[str, tuple[Callable, Any]], seeds: int,
                      programs: dict[str, tuple[Callable, Any]], seeds_of: dict[str, int]) -> None:
    """Compile each function (name -> (it, its argument for `seeds`: one key, or `seeds` keys to
    vmap over)) ahead of time into programs[f"{name}_{seeds}"] = (compiled, argument), and record
    seeds_of[that name] = seeds: the programs `time_rounds` and `floor_rows` take."""
    import jax

    for name, (function, argument) in functions.items():
        function = function if seeds == 1 else jax.vmap(function)
        programs[f"{name}_{seeds}"] = (jax.jit(function).lower(argument).compile(), argument)
        seeds_of[f"{name}_{seeds}"] = seeds


def time_rounds(programs: dict[str, tuple[Callable, Any]], repeats: int) -> dict[str, list[float]]:
    """name -> wall seconds of each of `repeats` rounds: every compiled program (name -> (it, its
    argument)) run once untimed, then once per round, in turn, so all see the same host."""
    import jax

    for compiled, argument in programs.values():
        jax.block_until_ready(compiled(argument))
    walls = {name: [] for name in programs}
    for _ in range(repeats):
        for name, (compiled, argument) in programs.items():
            start = time.perf_counter()
            jax.block_until_ready(compiled(argument))
            walls[name].append(time.perf_counter() - start)
    return walls


def plain_products_step(weights: list, x: Any, target: Any = None) -> tuple[list, Any]:
    """One forward and backward pass of a stack of plain matrix products, and nothing else.

    weights [n_0, n_1], [n_1, n_2], ...; x [B, n_0]. The forward products, the weight gradients and
    the input gradients of every layer but the first, for an error of (output - target), target
    [B, n_L] or None (zero). Returns (the weights moved by 1e-6 x their gradients, so that no step
    can be skipped or hoisted, the output [B, n_L]). What a benchmark's floor computes."""
    activations = [x]
    for w in weights:
        activations.append(activations[-1] @ w)
    error = activations[-1] if target is None else activations[-1] - target
    gradients = []
    for layer in reversed(range(len(weights))):
        gradients.append(activations[layer].T @ error)
        if layer > 0:
            error = error @ weights[layer].T
    gradients.reverse()
    return [w - 1e-6 * g for w, g in zip(weights, gradients)], activations[-1]


def products_flops(sizes: Sequence[int], batch: int, backward: bool = True) -> int:
    """Floating-point operations (2 per multiply-add) of `plain_products_step` on layer widths
    `sizes` (n_0 .. n_L) and `batch` rows: the forward 2BP with P = sum of n_(l-1) n_l, and with
    `backward` the weight gradients 2BP and the input gradients 2B(P - n_0 n_1)."""
    products = sum(i * o for i, o in zip(sizes[:-1], sizes[1:]))
    if not backward:
        return 2 * batch * products
    return 2 * batch * (3 * products - sizes[0] * sizes[1])


def floor_rows(walls: dict[str, list[float]], seeds: dict[str, int], env_steps: int,
               flops_per_seed: float) -> dict[str, dict]:
    """Per program: its rounds, median, env steps/s (aggregate over seeds) and the GFLOP/s of
    the run's products (`flops_per_seed` per seed) at that median."""
    rows = {}
    for name, rounds in walls.items():
        median = float(np.median(rounds))
        rows[name] = {"seeds": seeds[name], "run_s": rounds, "median_run_s": median,
                      "env_steps_per_s": seeds[name] * env_steps / median,
                      "products_gflop_per_s": seeds[name] * flops_per_seed / median / 1e9}
    return rows


def floor_arguments(prog: str, doc: str, total_timesteps: int, out_name: str) -> Any:
    """The command line both floor scripts take (dqn_roofline.py, ppo_roofline.py), parsed;
    `prog` is how the script is run (`python -m benchmarks.NAME`)."""
    import argparse

    parser = argparse.ArgumentParser(prog=prog, description=doc.splitlines()[0])
    parser.add_argument("--total-timesteps", type=int, default=total_timesteps)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--purejaxrl", default=None, help="path of a PureJaxRL checkout")
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / out_name)
    return parser.parse_args()


def print_floor_rows(rows: dict[str, dict]) -> None:
    """One line per program of `floor_rows`: median, env steps/s, the products' GFLOP/s."""
    for name, row in rows.items():
        print(f"{name:24s} {row['median_run_s']:7.3f} s  {row['env_steps_per_s']:10,.0f} env steps/s "
              f"({'aggregate' if row['seeds'] > 1 else 'one seed'}), its products at "
              f"{row['products_gflop_per_s']:5.1f} GFLOP/s", flush=True)


def peer_over_floors(rows: dict[str, dict], peer: str, floors: Sequence[str],
                     seed_counts: Sequence[int]) -> dict[str, dict]:
    """{"median" | "fastest_rounds": {seeds: {floor: the peer's run time over the floor's}}}: the
    most a program whose time includes the floor could beat the peer by. Rows are named
    f"{program}_{seeds}". Fastest rounds too: this host's multi-seed runs switch between a fast
    and a slow regime (up to 1.6x apart), so medians can pair different regimes."""
    def ratio(pick):
        return {str(s): {floor: pick(rows[f"{peer}_{s}"]) / pick(rows[f"{floor}_{s}"]) for floor in floors}
                for s in seed_counts}
    return {"median": ratio(lambda row: row["median_run_s"]),
            "fastest_rounds": ratio(lambda row: min(row["run_s"]))}


def run_worker(module: str, args: Sequence[str], env: dict | None = None, timeout: int = 1800) -> dict:
    """Run `python -m module --worker ARGS` in a fresh process (the repository on its path; a
    script passes its own `__spec__.name`) and return the JSON object its last stdout line
    holds; RuntimeError with its stderr if it fails."""
    root = Path(__file__).resolve().parent.parent
    done = subprocess.run([sys.executable, "-m", module, "--worker", *args], capture_output=True,
                          text=True, timeout=timeout,
                          env={**os.environ, **(env or {}), "PYTHONPATH": str(root)})
    if done.returncode != 0:
        raise RuntimeError(f"worker {list(args)} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def lowered_train(program: str, seeds: int, purejaxrl: str | None) -> tuple[Any, float]:
    """(the lowered train program, trace + lower seconds) that compile_time.py times and
    probes/compile_anatomy.py takes apart: one CartPole-v1 run of `program` ("ppo", "dqn",
    "reinforce" or "purejaxrl_ppo"), `seeds` > 1 vmapped over keys. rljax's as README calls it,
    `jax.jit(algo.train)(key, config)` (the config an argument, its leaves traced), DQN at
    PureJaxRL's config (`dqn.REFERENCE_DEFAULTS`); PureJaxRL's PPO as its own `make_train` gives
    it, on the PPO config (benchmarks/ppo.py's adapter, `purejaxrl` its checkout)."""
    import jax

    from rljax import algos

    if program == "purejaxrl_ppo":
        from benchmarks import ppo as ppo_benchmark  # the PureJaxRL adapter

        module, _ = ppo_benchmark.load_purejaxrl(purejaxrl)
        config = algos.get("ppo").Config(env_id="CartPole-v1")
        train = module.make_train(ppo_benchmark.purejaxrl_config(config))
        args, in_axes = (jax.random.PRNGKey(0),), (0,)
    else:
        algo = algos.get(program)
        config = algo.Config(env_id="CartPole-v1", **getattr(algo, "REFERENCE_DEFAULTS", {}))
        train, args, in_axes = algo.train, (jax.random.key(0), config), (0, None)
    if seeds > 1:
        train = jax.vmap(train, in_axes=in_axes)
        args = (jax.random.split(args[0], seeds), *args[1:])
    start = time.perf_counter()
    lowered = jax.jit(train).lower(*args)
    return lowered, time.perf_counter() - start


def write_json(path: Path, payload: dict[str, Any]) -> None:
    """Write `payload` as indented JSON, creating the folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2, default=_jsonable) + "\n")


def _jsonable(value: Any) -> Any:
    if isinstance(value, (np.generic,)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def sweep_cell(module: Any, config: Any, num_seeds: int, seed: int, eval_episodes: int,
               target_mean: float | None, floor: float | None) -> tuple[dict[str, Any], dict]:
    """Train `num_seeds` seeds of `config` in one `rljax.runtime.sweep.sweep` program, evaluate each
    greedily over `eval_episodes` episodes and judge the target (the mean over seeds at least
    `target_mean`, every seed at least `floor` where set, nothing diverged; None: reported only).

    Returns (the results entry every cell shares: config, per-seed means, mean, IQM with its
    stratified-bootstrap 95% CI, min, max, target, verdict, divergence, timing; the sweep's result).
    """
    import jax

    from rljax.runtime import sweep
    from rljax.core.config import to_dict

    start = time.perf_counter()
    result = sweep.sweep(module, jax.random.key(seed), config, num_seeds=num_seeds,
                         num_eval_episodes=eval_episodes)
    wall_s = time.perf_counter() - start
    per_seed = result["eval_returns"][0].mean(axis=-1)
    score, low, high = stats.iqm_ci(per_seed, num_resamples=10_000)
    mean, worst = float(per_seed.mean()), float(per_seed.min())
    diverged = int(result["summary"][0]["diverged"])
    meets = None
    if target_mean is not None:
        meets = bool(mean >= target_mean and (floor is None or worst >= floor) and not diverged)
    timing = result["timing"][0]
    entry = {
        "config": to_dict(config),
        "num_seeds": num_seeds,
        "seed": seed,
        "eval_episodes": eval_episodes,
        "per_seed_mean_eval": per_seed.tolist(),
        "mean": mean,
        "iqm": float(score),
        "iqm_ci95": [float(low), float(high)],
        "min": worst,
        "max": float(per_seed.max()),
        "target_mean": target_mean,
        "target_floor": floor,
        "meets_target": meets,
        "diverged": diverged,
        "compile_s": timing["compile_s"],
        "run_s": timing["run_s"],
        "wall_s": wall_s,
        "num_devices": timing["num_devices"],
    }
    return entry, result


def cell_line(name: str, entry: dict[str, Any], extra: str = "") -> str:
    """One printed line per cell: mean, IQM [CI], worst seed, divergence, `extra`, the verdict."""
    low, high = entry["iqm_ci95"]
    meets = entry["meets_target"]
    verdict = "" if meets is None else ("  meets target" if meets else "  MISSES target")
    return (f"{name:32s} mean {entry['mean']:8.1f}  IQM {entry['iqm']:8.1f} [{low:.1f}, {high:.1f}]"
            f"  worst {entry['min']:8.1f}  diverged {entry['diverged']}{extra}{verdict}")


def run_cells(previous: dict[str, Any], names: Sequence[str], order: Sequence[str],
              run_cell: Callable[[str], dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """`run_cell(name)` for each of `names`, each entry with its own provenance block, merged
    into `previous` (the cells a results file already holds: the others are kept); returned in
    `order`."""
    cells = dict(previous)
    for name in names:
        block = provenance()
        cells[name] = run_cell(name)
        cells[name]["provenance"] = finish(block)
    return {name: cells[name] for name in order if name in cells}


def read_results(path: Path) -> dict[str, Any]:
    """A results file's content, or {} if it does not exist yet."""
    return json.loads(path.read_text()) if path.exists() else {}
