"""What a user waits for: compile times beside PureJaxRL's, the persistent cache, repeated sweeps.

Every measurement runs in a fresh process, so no in-memory cache of jax serves it:
1. per-program compile time (trace + lower + XLA compile) of rljax's PPO, DQN and REINFORCE and
   of PureJaxRL's PPO on the same config, 1 seed and 8 vmapped seeds, the two libraries
   alternating, median of `--repeats`; each program twice: with XLA's default compile options
   (a plain `jax.jit(train)`) and with `rljax.runtime.cache.compiler_options()` (LLVM -O2, as rljax's
   command line, sweeps and grids compile), PureJaxRL's too, so the same knob is on both sides;
2. the CLI cold and warm: `rljax train ppo --env CartPole-v1 --seeds 8 --total-timesteps 40960`
   and `rljax reproduce --quick`, each in fresh processes with one fresh cache folder, once cold
   and then `--repeats` times warm (wall time of the whole command, warm: the median, and whether
   every run's result is the cold run's: metrics.csv byte for byte, seed_experiment.json's
   per-seed summary and claims);
3. two `sweep.sweep` calls in one process (8 PPO seeds, CartPole, 125k steps each, 100
   evaluation episodes) on 1 and on 2 CPU devices, and what the evaluation costs (the members'
   100-episode evaluation alone, compiled apart and sharded as in the sweep, timed after
   it: it always plays the time limit's 500 steps, so fresh parameters cost what trained ones
   do); beside them the per-core bound of the two-device
   call: the same sweep of 4 seeds (one device's share) on one device in a process pinned to
   one core. Each call records its process CPU time over its wall time (cores busy).
Writes results/compile_time.json with the provenance block.

    python -m benchmarks.compile_time --purejaxrl /path/to/purejaxrl [--repeats 3] [--skip-cli]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


# ---------------------------------------------------------------------------------------------
# workers (each in its own process)


OPTIONS = ("xla_default", "rljax")


def compile_worker(program: str, seeds: int, purejaxrl: str | None, options: str) -> dict:
    from benchmarks._common import lowered_train

    from rljax.runtime import cache

    os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
    compiler_options = cache.compiler_options() if options == "rljax" else {}
    lowered, lower_s = lowered_train(program, seeds, purejaxrl)
    start = time.perf_counter()
    lowered.compile(compiler_options or None)
    compile_s = time.perf_counter() - start
    return {"program": program, "seeds": seeds, "options": options,
            "compiler_options": compiler_options, "trace_lower_s": lower_s,
            "xla_compile_s": compile_s, "total_s": lower_s + compile_s}


def sweep_worker(devices: int, seeds: int = 8, one_core: bool = False) -> dict:
    """Two sweep calls, then the evaluation alone; `one_core` pins this process to one core first."""
    os.environ["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    if one_core:
        # before jax starts: XLA sizes its thread pools from the cores this process may use
        # (Linux only, as `taskset` is)
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    import hashlib

    from benchmarks._common import usable_cores

    import jax
    import numpy as np

    from rljax.runtime import sweep
    from rljax.algos import ppo

    config = ppo.Config(env_id="CartPole-v1", total_timesteps=125_000)
    calls = []
    for episodes in (100, 100):
        start, cpu_start = time.perf_counter(), time.process_time()
        result = sweep.sweep(ppo, jax.random.key(0), config, num_seeds=seeds, num_eval_episodes=episodes)
        wall = time.perf_counter() - start
        calls.append({"eval_episodes": episodes, "wall_s": wall,
                      "cores_busy": (time.process_time() - cpu_start) / wall,
                      "compile_s": result["timing"][0]["compile_s"], "run_s": result["timing"][0]["run_s"]})
    digest = hashlib.sha256()  # of the second call's results
    for name in sorted(result["metrics"]):
        digest.update(np.ascontiguousarray(result["metrics"][name]).tobytes())
    digest.update(np.ascontiguousarray(result["eval_returns"]).tobytes())
    return {"devices": len(jax.devices()), "seeds": seeds, "one_core": one_core,
            "cores_available": usable_cores(), "calls": calls,
            "evaluation_alone_s": _evaluation_alone(config, seeds, 100),
            "results_sha256": digest.hexdigest()}


def _evaluation_alone(config, members: int, episodes: int) -> float:
    """Seconds of `members` greedy evaluations of `episodes` episodes each, one vmapped program
    sharded over every device as `sweep` shards its members (median of 3 runs after a warm-up)."""
    import jax

    from rljax.runtime import engine
    from rljax.algos import ppo

    sharding = engine.member_layout(members, pad=True).sharding
    keys = jax.random.split(jax.random.key(1), members)
    states = jax.device_put(jax.vmap(ppo.init, in_axes=(0, None))(keys, config), sharding)
    keys = jax.device_put(keys, sharding)
    program = jax.jit(jax.vmap(lambda key, state: ppo.evaluate(key, config, state, episodes)),
                      out_shardings=sharding).lower(keys, states).compile()
    jax.block_until_ready(program(keys, states))
    walls = []
    for _ in range(3):
        start = time.perf_counter()
        jax.block_until_ready(program(keys, states))
        walls.append(time.perf_counter() - start)
    return statistics.median(walls)


# ---------------------------------------------------------------------------------------------
# the CLI, cold and warm


OUTCOME_KEYS = ("summary", "claims")  # of seed_experiment.json: everything but times and provenance


def cli_cold_warm(name: str, command: list[str], metrics_file: str, workdir: Path, warm_runs: int) -> dict:
    """`rljax COMMAND` once with an empty cache folder, then `warm_runs` times with the cache it
    filled, each in a fresh process: wall times (warm: their median) and whether every run's
    outcome is the cold run's."""
    cache = workdir / f"cache-{name}"
    runs = []
    for attempt in ["cold"] + [f"warm{i}" for i in range(warm_runs)]:
        out = workdir / f"{name}-{attempt}"
        env = {**os.environ, "RLJAX_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
        start = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "rljax", *command, "--out", str(out)], cwd=workdir,
                              env=env, capture_output=True, text=True, timeout=1800)
        wall = time.perf_counter() - start
        if done.returncode != 0:
            raise RuntimeError(f"{command} failed:\n{done.stderr[-3000:]}")
        runs.append({"attempt": attempt, "wall_s": wall, "out": out})
    outputs = [run["out"] / metrics_file for run in runs]
    if metrics_file.endswith(".json"):
        # seed_experiment.json also holds wall times and provenance, which differ by design;
        # the outcome is its per-seed summary and the claims' verdicts
        outcomes = [{key: json.loads(path.read_text())[key] for key in OUTCOME_KEYS} for path in outputs]
    else:
        outcomes = [path.read_bytes() for path in outputs]
    same = all(outcome == outcomes[0] for outcome in outcomes[1:])
    cache_mb = sum(f.stat().st_size for f in cache.rglob("*") if f.is_file()) / 2**20
    warm = statistics.median(run["wall_s"] for run in runs[1:])
    return {
        "command": "rljax " + " ".join(command),
        "cold_wall_s": runs[0]["wall_s"],
        "warm_wall_s": warm,
        "warm_samples_s": [run["wall_s"] for run in runs[1:]],
        "warm_over_cold": warm / runs[0]["wall_s"],
        "identical_" + metrics_file.replace(".", "_"): same,
        "cache_mb": cache_mb,
    }


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.compile_time",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--purejaxrl", default=None, help="path to a PureJaxRL checkout")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--skip-cli", action="store_true")
    parser.add_argument("--skip-sweep", action="store_true")
    parser.add_argument("--out", default=str(ROOT / "results" / "compile_time.json"))
    args = parser.parse_args()

    from benchmarks import _common

    provenance = _common.provenance(args.purejaxrl)
    result: dict = {"provenance": provenance}

    programs = ["ppo"] + (["purejaxrl_ppo"] if args.purejaxrl else []) + ["dqn", "reinforce"]
    samples: dict[tuple, list] = {}
    for _ in range(args.repeats):
        for seeds in (1, 8):
            for options in OPTIONS:
                for program in programs:  # alternating: PPO, PureJaxRL, ... in each round
                    row = _common.run_worker(__spec__.name, ["compile", program, str(seeds),
                                                              args.purejaxrl or "", options])
                    samples.setdefault((program, seeds, options), []).append(row)
                    print(f"{program} x{seeds} ({options} options): trace+lower "
                          f"{row['trace_lower_s']:.1f} s, XLA {row['xla_compile_s']:.1f} s", flush=True)
    compile_rows = []
    for (program, seeds, options), rows in samples.items():
        compile_rows.append({
            "program": program, "seeds": seeds, "options": options,
            "compiler_options": rows[0]["compiler_options"],
            "median_total_s": statistics.median(r["total_s"] for r in rows),
            "median_trace_lower_s": statistics.median(r["trace_lower_s"] for r in rows),
            "median_xla_compile_s": statistics.median(r["xla_compile_s"] for r in rows),
            "samples_total_s": [r["total_s"] for r in rows],
        })
    result["compile"] = compile_rows
    if args.purejaxrl:
        by = {(r["program"], r["seeds"], r["options"]): r["median_total_s"] for r in compile_rows}
        ratio = lambda ours, theirs: {  # noqa: E731
            str(s): by[("ppo", s, ours)] / by[("purejaxrl_ppo", s, theirs)] for s in (1, 8)}
        # both with XLA's defaults: the programs alone
        result["ppo_compile_over_purejaxrl"] = ratio("xla_default", "xla_default")
        # rljax as its own entry points compile it, PureJaxRL as its users run it
        result["ppo_compile_rljax_options_over_purejaxrl_default"] = ratio("rljax", "xla_default")
        # both with rljax's options
        result["ppo_compile_over_purejaxrl_both_rljax_options"] = ratio("rljax", "rljax")
        result["compile_rljax_options_over_xla_default"] = {
            f"{program}_{s}": by[(program, s, "rljax")] / by[(program, s, "xla_default")]
            for program in programs for s in (1, 8)}
        for name in ("ppo_compile_over_purejaxrl", "ppo_compile_rljax_options_over_purejaxrl_default",
                     "ppo_compile_over_purejaxrl_both_rljax_options", "compile_rljax_options_over_xla_default"):
            print(name, result[name], flush=True)

    if not args.skip_cli:
        workdir = Path(tempfile.mkdtemp(prefix="rljax-compile-time-"))
        try:
            result["cli"] = [
                cli_cold_warm("train", ["train", "ppo", "--env", "CartPole-v1", "--seeds", "8",
                                        "--total-timesteps", "40960", "--no-progress"],
                              "metrics.csv", workdir, args.repeats),
                cli_cold_warm("reproduce", ["reproduce", "--quick"], "seed_experiment.json", workdir,
                              args.repeats),
            ]
        finally:
            shutil.rmtree(workdir, ignore_errors=True)
        for row in result["cli"]:
            print(f"{row['command']}: cold {row['cold_wall_s']:.1f} s, warm {row['warm_wall_s']:.1f} s "
                  f"({row['warm_over_cold']:.2f}x)", flush=True)

    if not args.skip_sweep:
        # alternating 1- and 2-device processes, `repeats` of each: one process's second call
        # varies by up to 40% between runs on this machine
        sweeps, bounds = [], []
        for _ in range(args.repeats):
            sweeps += [_common.run_worker(__spec__.name, ["sweep", str(devices)]) for devices in (1, 2)]
            bounds.append(_common.run_worker(__spec__.name, ["sweep", "1", "4", "one-core"]))
        second = {d: statistics.median(s["calls"][1]["wall_s"] for s in sweeps if s["devices"] == d)
                  for d in (1, 2)}
        bound = statistics.median(b["calls"][1]["wall_s"] for b in bounds)
        result["sweep"] = {
            "config": "ppo.Config(env_id='CartPole-v1', total_timesteps=125_000), num_seeds=8",
            "runs": sweeps,
            "median_second_call_wall_s": {str(d): v for d, v in second.items()},
            "second_call_speedup_2_devices": second[1] / second[2],
            "same_results_on_1_and_2_devices": len({s["results_sha256"] for s in sweeps}) == 1,
            # the 8 x 100-episode evaluation timed alone, and as a share of the second call
            "evaluation_alone_s": {
                str(d): statistics.median(s["evaluation_alone_s"] for s in sweeps if s["devices"] == d)
                for d in (1, 2)},
            "evaluation_share_of_second_call": {
                str(d): statistics.median(s["evaluation_alone_s"] / s["calls"][1]["wall_s"]
                                          for s in sweeps if s["devices"] == d) for d in (1, 2)},
            "median_second_call_cores_busy": {
                str(d): statistics.median(s["calls"][1]["cores_busy"] for s in sweeps if s["devices"] == d)
                for d in (1, 2)},
            # what each of the two devices does (4 of the 8 seeds) alone on one core: the most
            # a second device can make of a second core
            "per_core_bound": {"runs": bounds, "median_second_call_wall_s": bound,
                               "two_devices_over_bound": second[2] / bound,
                               "one_device_over_bound": second[1] / bound},
        }
        print(json.dumps(result["sweep"], indent=1, default=str), flush=True)

    _common.finish(provenance)
    _common.write_json(Path(args.out), result)
    print("wrote", args.out)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        kind = sys.argv[2]
        if kind == "compile":
            out = compile_worker(sys.argv[3], int(sys.argv[4]), sys.argv[5] or None, sys.argv[6])
        else:
            # sweep DEVICES [SEEDS [one-core]]
            devices, seeds = int(sys.argv[3]), int(sys.argv[4]) if len(sys.argv) > 4 else 8
            out = sweep_worker(devices, seeds, one_core=sys.argv[5:6] == ["one-core"])
        print(json.dumps(out))
    else:
        main()
