"""What importing rljax costs a fresh process, with gymnax's plotting libraries and without.

gymnax's package `__init__` imports every gymnax environment, and some of those import seaborn
(with scipy.stats and pandas) and matplotlib.pyplot for their renderers; rljax's environments
import gymnax with those two deferred to their first use (rljax/envs/_gymnax.py). Each round
starts three fresh processes, in turn, that time with `time.perf_counter` inside the process:
- `import jax`, then `import rljax.envs` (what `rljax train` and every user's script pay);
- `import jax`, then `import gymnax` (gymnax's own import, plotting libraries included), then
  `import rljax.envs`: the cost without the deferral, as a process that imports gymnax first has it;
- `import jax`, then `import seaborn, matplotlib.pyplot` alone.
Writes the median of `--rounds` rounds per case to results/import_time.json with the provenance.

    python -m benchmarks.import_time [--rounds 7]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

_CHILD = """
import json, sys, time
start = time.perf_counter()
import jax
times = {{"jax_s": time.perf_counter() - start}}
for label, statement in {steps!r}:
    start = time.perf_counter()
    exec(statement)
    times[label] = time.perf_counter() - start
plotting = ("seaborn", "scipy.stats", "pandas", "matplotlib.pyplot")
times["plotting_modules_loaded"] = [name for name in plotting if name in sys.modules]
print(json.dumps(times))
"""

CASES = {
    "rljax_envs": [("rljax_envs_s", "import rljax.envs")],
    "gymnax_first": [("gymnax_s", "import gymnax"), ("rljax_envs_s", "import rljax.envs")],
    "plotting_alone": [("plotting_s", "import seaborn, matplotlib.pyplot")],
}


def run_case(steps: list[tuple[str, str]]) -> dict:
    """One fresh process running `steps` after `import jax`: its timings (seconds)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", _CHILD.format(steps=steps)], capture_output=True,
                          text=True, timeout=300, env=env, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.import_time", description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "import_time.json")
    args = parser.parse_args()

    from rljax.tools import machine

    provenance = machine.provenance()
    samples: dict[str, list[dict]] = {name: [] for name in CASES}
    for _ in range(args.rounds):
        for name, steps in CASES.items():
            samples[name].append(run_case(steps))
    machine.finish(provenance)

    results = {}
    for name, runs in samples.items():
        keys = [key for key in runs[0] if key.endswith("_s")]
        results[name] = {key: statistics.median(run[key] for run in runs) for key in keys}
        results[name]["after_jax_s"] = statistics.median(
            sum(run[key] for key in keys if key != "jax_s") for run in runs)
        results[name]["plotting_modules_loaded"] = runs[-1]["plotting_modules_loaded"]
        results[name]["samples"] = runs
    saved = results["gymnax_first"]["after_jax_s"] - results["rljax_envs"]["after_jax_s"]
    payload = {"rounds": args.rounds, "cases": results, "deferral_saves_s": saved,
               "provenance": provenance}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(payload, indent=2) + "\n")
    for name, result in results.items():
        print(f"{name:15s} jax {result['jax_s']:.2f} s, then {result['after_jax_s']:.2f} s "
              f"(plotting modules loaded: {result['plotting_modules_loaded']})")
    print(f"the deferral saves {saved:.2f} s per process -> {args.out}")


if __name__ == "__main__":
    main()
