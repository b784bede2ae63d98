"""Wall-clock time to a solved Pendulum-v1 (mean over 8 seeds of the greedy evaluation >= -200),
compile included: rljax's tuned SAC and TD3 beside SBX's and Stable-Baselines3's SAC.

rljax: `sac.tuned("Pendulum-v1")` and `td3.tuned("Pendulum-v1")`, all seeds vmapped in one
program (sharded over the CPU devices, as benchmarks/presets.py runs its cells), evaluated
greedily in the same program; the wall time is the whole cell, trace and compile included, with no
compilation cache. SBX and SB3: SAC with rl-baselines3-zoo's Pendulum-v1 hyperparameters
(hyperparams/sac.yml: 20k steps, learning rate 1e-3, the rest SAC's defaults), each under its own
Python (a venv with the library; never a dependency of rljax), the seeds one after another in
one process as a user would run them (benchmarks/sb3_pendulum.py), each library's time per seed
to a trained agent beside rljax's whole program over its seeds.

    python -m benchmarks.sac_time_to_solve --sbx-python /work/peers/sbx-venv/bin/python \\
        --sb3-python /work/peers/sb3-venv/bin/python
    python -m benchmarks.sac_time_to_solve --only rljax            # rljax's cells alone
    python -m benchmarks.sac_time_to_solve --only sb3 --sb3-python PY --peer-seeds 2 --out /tmp/sb3.json
    python -m benchmarks.sac_time_to_solve --only rljax --merge /tmp/sb3.json   # the runs, one file
    python -m benchmarks.sac_time_to_solve --merge-only --merge /tmp/rljax.json /tmp/sb3.json

Writes results/sac_time_to_solve.json; a run with --only replaces only the entries it ran, each
with its own provenance block (the machine, its load before and after).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from rljax.runtime.devices import use_cpu_cores  # (imports no jax)

if "XLA_FLAGS" not in os.environ:  # one CPU device per core, as benchmarks/presets.py
    use_cpu_cores()

from benchmarks import _provenance  # noqa: E402
from benchmarks._common import (  # noqa: E402
    RESULTS_DIR, cell_line, finish, read_results, sweep_cell, write_json,
)

SOLVED = -200.0
RLJAX_CELLS = ("sac", "td3")
PEERS = ("sbx", "sb3")
OUT = RESULTS_DIR / "sac_time_to_solve.json"


def command_line(argv: list[str], pythons: dict[str, str | None]) -> list[str]:
    """argv with each peer's Python path (a local venv) replaced by "<NAME python>"."""
    hidden = {path: f"<{name} python>" for name, path in pythons.items() if path}
    words = []
    for word in argv:
        flag, equals, value = word.partition("=")
        words.append(hidden.get(word, f"{flag}={hidden[value]}" if equals and value in hidden else word))
    return words


def run_rljax(name: str, seeds: int, eval_episodes: int) -> dict:
    """rljax's tuned `name` ("sac" or "td3") on Pendulum-v1, `seeds` seeds in one program."""
    from rljax.algos import sac, td3

    module = {"sac": sac, "td3": td3}[name]
    config = module.tuned("Pendulum-v1")
    entry, _ = sweep_cell(module, config, seeds, 0, eval_episodes, SOLVED, None)
    entry["env_steps_per_seed"] = config.total_timesteps
    entry["wall_s_per_seed"] = entry["wall_s"] / seeds
    print(cell_line(f"rljax {name} Pendulum-v1", entry,
                    f"  wall {entry['wall_s']:.1f} s ({entry['compile_s']:.1f} s compile)"), flush=True)
    return entry


def run_peer(library: str, python: str, seeds: int, eval_episodes: int) -> dict:
    """`python -m benchmarks.sb3_pendulum` under `python` (the library's venv): its JSON output,
    with the wall time of the whole process (imports and all)."""
    start = time.perf_counter()
    out = subprocess.run([python, "-m", "benchmarks.sb3_pendulum", "--library", library,
                          "--seeds", str(seeds), "--eval-episodes", str(eval_episodes)],
                         check=True, capture_output=True, text=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    result["process_wall_s"] = time.perf_counter() - start
    sac = result["sac"]
    print(f"{library} SAC Pendulum-v1: mean {sac['mean']:.1f}, worst {sac['min']:.1f}, "
          f"{sac['train_s_per_seed']:.0f} s per seed to a trained agent", flush=True)
    return result


def ratios(entries: dict) -> dict:
    """Each peer's seconds per seed (build and train) over each rljax cell's (its whole program's
    wall over its seeds), and over rljax's whole program: how many times faster rljax is."""
    out = {}
    for peer in PEERS:
        if peer not in entries:
            continue
        theirs = entries[peer]["sac"]["train_s_per_seed"]
        for name in RLJAX_CELLS:
            if name in entries:
                out[f"{peer}_per_seed_over_rljax_{name}_per_seed"] = theirs / entries[name]["wall_s_per_seed"]
                out[f"{peer}_per_seed_over_rljax_{name}_all_seeds"] = theirs / entries[name]["wall_s"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.sac_time_to_solve",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", choices=[*RLJAX_CELLS, "rljax", *PEERS], default=None,
                        help="run only these (rljax: both of its cells); default: all given")
    parser.add_argument("--seeds", type=int, default=8, help="rljax's seeds (one program)")
    parser.add_argument("--peer-seeds", type=int, default=8, help="seeds of each peer, one after another")
    parser.add_argument("--eval-episodes", type=int, default=20, help="greedy episodes per seed, every library")
    parser.add_argument("--sbx-python", help="a Python with sbx-rl (separate venv)")
    parser.add_argument("--sb3-python", help="a Python with stable-baselines3 and torch (separate venv)")
    parser.add_argument("--merge", nargs="+", default=[],
                        help="results files of earlier runs (--out elsewhere) whose entries to keep")
    parser.add_argument("--merge-only", action="store_true", help="run nothing: only merge --merge's files")
    parser.add_argument("--out", default=str(OUT))
    args = parser.parse_args()

    wanted = set() if args.merge_only else set(args.only or [*RLJAX_CELLS, *PEERS])
    if "rljax" in wanted:
        wanted |= set(RLJAX_CELLS)
    pythons = {"sbx": args.sbx_python, "sb3": args.sb3_python}

    out = Path(args.out)
    argv = command_line(sys.argv, pythons)
    whole = _provenance.provenance(argv=argv)
    entries = {}
    for name in RLJAX_CELLS:
        if name in wanted:
            block = _provenance.provenance(argv=argv)
            entries[name] = run_rljax(name, args.seeds, args.eval_episodes)
            entries[name]["provenance"] = finish(block)
    for peer in PEERS:
        if peer in wanted and pythons[peer]:
            block = _provenance.provenance(argv=argv)
            entries[peer] = run_peer(peer, pythons[peer], args.peer_seeds, args.eval_episodes)
            entries[peer]["provenance"] = finish(block)
    # read last, so that runs of other entries that ended meanwhile are kept
    previous = read_results(out).get("entries", {})
    for other in args.merge:  # each entry keeps the provenance block it ran under
        previous.update(read_results(Path(other)).get("entries", {}))
    merged = {**previous, **entries}
    payload = {"env_id": "Pendulum-v1", "solved_mean": SOLVED, "eval_episodes": args.eval_episodes,
               "entries": {k: merged[k] for k in (*RLJAX_CELLS, *PEERS) if k in merged}}
    payload["speedups"] = ratios(payload["entries"])
    payload["provenance"] = finish(whole)  # this run's; each entry carries the one it ran under
    for key, value in payload["speedups"].items():
        print(f"{key}: {value:.1f}x")
    write_json(out, payload)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
