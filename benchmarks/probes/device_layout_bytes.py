"""Whether a seed's bytes depend on how many seeds share its device: `rljax train` with S seeds on
1 CPU device and on 2 (`--cpu-devices`), the two metrics.csv files compared byte for byte, for
each S. Writes results/probes/device_layout_bytes.json with the machine.

    python -m benchmarks.probes.device_layout_bytes [--algo ppo] [--seeds 2 4 8]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks import _common


def metrics_bytes(algo: str, env_id: str, seeds: int, devices: int, steps: int, folder: Path) -> bytes:
    """metrics.csv of `rljax --cpu-devices DEVICES train ALGO --seeds SEEDS` in a fresh process."""
    out = folder / f"{seeds}_seeds_{devices}_devices"
    subprocess.run([sys.executable, "-m", "rljax", "--cpu-devices", str(devices), "train", algo,
                    "--env", env_id, "--seeds", str(seeds), "--total-timesteps", str(steps),
                    "--no-progress", "--no-cache", "--out", str(out)],
                   check=True, capture_output=True, text=True)
    return (out / "metrics.csv").read_bytes()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.probes.device_layout_bytes",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--algo", default="ppo")
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--seeds", type=int, nargs="+", default=[2, 4, 8])
    parser.add_argument("--total-timesteps", type=int, default=40_960)
    args = parser.parse_args(argv)
    provenance = _common.provenance()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seeds in args.seeds:
            one, two = (metrics_bytes(args.algo, args.env, seeds, d, args.total_timesteps, Path(tmp))
                        for d in (1, 2))
            rows.append({"seeds": seeds, "identical_on_1_and_2_devices": one == two})
            print(f"{args.algo} {args.env}, {seeds} seeds: 1 vs 2 devices "
                  + ("identical" if one == two else "differ"))
    _common.write_json(_common.PROBE_RESULTS_DIR / "device_layout_bytes.json", {
        "probe": "device_layout_bytes", "algo": args.algo, "env_id": args.env,
        "total_timesteps": args.total_timesteps, "results": rows,
        "provenance": _common.finish(provenance),
    })
    return 0


if __name__ == "__main__":
    sys.exit(main())
