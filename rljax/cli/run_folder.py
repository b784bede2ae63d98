"""Run folders: creating them, their JSON and metrics.csv files, status.json, and loading a run
back (config.json and its checkpoint).
"""

from __future__ import annotations

import csv
import datetime
import json
import os
import shutil
from pathlib import Path
from typing import Any

from rljax.cli.options import UsageError


def prepare_run_folder(out: str | None, algo: str, env_id: str, overwrite: bool) -> Path:
    """Create the run folder; an existing one is an error unless `overwrite`."""
    if out is None:
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        out = os.path.join("runs", f"{algo}-{env_id}-{stamp}")
    path = Path(out)
    if path.exists():
        if not overwrite:
            raise UsageError(f"run folder {path} exists; pass --overwrite to replace it")
        if not (path / "config.json").exists() and any(path.iterdir()):
            raise UsageError(f"{path} exists and is not an rljax run folder; refusing to replace it")
        shutil.rmtree(path)
    path.mkdir(parents=True)
    return path


def write_json(path: Path, data: Any) -> None:
    """`data` as indented JSON at `path`, written atomically (numpy values as lists)."""
    from rljax.runtime.atomic import atomic_write

    text = (json.dumps(data, indent=2, default=_json_default) + "\n").encode()
    atomic_write(path, lambda handle: handle.write(text))


def _json_default(value: Any) -> Any:
    import numpy as np

    if isinstance(value, (np.generic, np.ndarray)):
        return value.tolist()
    return str(value)


def write_metrics_csv(path: Path, metrics: dict[str, Any]) -> None:
    """A row per iteration per seed: seed, iteration, then every scalar metric."""
    import numpy as np

    arrays = {k: np.asarray(v) for k, v in metrics.items()}
    scalar = {k: v for k, v in arrays.items() if v.ndim == 2}
    num_seeds, num_iterations = next(iter(scalar.values())).shape
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["seed", "iteration", *scalar])
        for s in range(num_seeds):
            for i in range(num_iterations):
                writer.writerow([s, i, *(_cell(scalar[k][s, i]) for k in scalar)])
    os.replace(tmp, path)


def _cell(value: Any) -> Any:
    if value.dtype == bool:
        return int(value)
    return value.item()


def read_metrics_csv(path: Path) -> dict[str, Any]:
    """metrics.csv back as arrays [seeds, iterations]."""
    import numpy as np

    with open(path) as handle:
        rows = list(csv.DictReader(handle))
    if not rows:
        raise UsageError(f"{path} holds no metrics")
    num_seeds = max(int(r["seed"]) for r in rows) + 1
    num_iterations = max(int(r["iteration"]) for r in rows) + 1
    out = {}
    for name in rows[0]:
        if name in ("seed", "iteration"):
            continue
        values = np.full((num_seeds, num_iterations), np.nan)
        for r in rows:
            values[int(r["seed"]), int(r["iteration"])] = float(r[name])
        out[name] = values
    return out


STATUS_FILE = "status.json"


def write_status(folder: Path, done_iterations: int, num_iterations: int, complete: bool) -> None:
    """status.json: whether the run is complete (summary written) and how far training got."""
    write_json(folder / STATUS_FILE, {
        "complete": complete,
        "iterations_done": done_iterations,
        "iterations_total": num_iterations,
        "updated": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    })


def run_is_complete(folder: Path) -> bool:
    """True once a run folder's training, metrics.csv and summary.json are all written."""
    status = folder / STATUS_FILE
    if status.is_file():
        return bool(json.loads(status.read_text()).get("complete", False))
    return (folder / "summary.json").is_file()  # a folder from before status.json


def load_run(folder: str) -> tuple[Path, dict, Any]:
    """(folder, config.json contents, Checkpoint) of a run folder, or UsageError."""
    from rljax.runtime import checkpoint

    path = Path(folder)
    if not (path / "config.json").is_file():
        raise UsageError(f"{path} is not an rljax run folder (no config.json)")
    info = json.loads((path / "config.json").read_text())
    try:
        ckpt = checkpoint.load(path / "checkpoint.msgpack")
    except checkpoint.CheckpointError as error:
        raise UsageError(str(error)) from None
    return path, info, ckpt
