"""Where a result came from: the machine, package versions, rljax's commit and the command line.

`machine_info()` is the machine record of a run folder's summary.json. `provenance()` is the
block a results file carries (`finish()` adds the load average after the measured work); the
benchmarks fill its `peers` with the peer implementations they load (benchmarks/_provenance.py).
"""

from __future__ import annotations

import datetime
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any, Sequence

PACKAGES = ("jax", "jaxlib", "flax", "optax", "chex", "gymnax", "gymnasium", "numpy")
"""The distributions whose versions every record carries (rljax's own comes from the package)."""

PROVENANCE_FIELDS = (
    "command", "date", "rljax", "python", "versions", "cpu", "cores", "platform", "devices",
    "load_average_before", "load_average_after", "peers",
)
"""The keys of a provenance block (`provenance()` then `finish()`)."""

_PACKAGE_DIR = Path(__file__).resolve().parents[1]


def _cpu_model() -> str:
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return cpu


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages, or None where the OS has none."""
    try:
        return list(os.getloadavg())
    except OSError:
        return None


def package_versions() -> dict[str, str | None]:
    """Versions of rljax (the imported package's own) and of `PACKAGES` (None: not installed)."""
    import importlib.metadata as metadata

    from rljax._version import __version__

    versions: dict[str, str | None] = {"rljax": __version__}
    for package in PACKAGES:
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = None
    return versions


def machine_info() -> dict[str, Any]:
    """The machine and package versions, recorded with every run and benchmark.

    Keys: cpu, load_average_1_5_15min, cores, platform, python, devices, versions, date (UTC).
    """
    import jax

    return {
        "cpu": _cpu_model(),
        "load_average_1_5_15min": load_average(),
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "devices": [str(d) for d in jax.devices()],
        "versions": package_versions(),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }


def _git(folder: Path, *args: str) -> str:
    done = subprocess.run(
        ["git", *args], cwd=folder, capture_output=True, text=True, timeout=30, check=False
    )
    if done.returncode != 0:
        raise RuntimeError(done.stderr.strip().splitlines()[-1] if done.stderr.strip() else
                           f"git {' '.join(args)} exited with {done.returncode}")
    return done.stdout.strip()


def git_state(folder: str | os.PathLike) -> dict[str, Any]:
    """{"commit": hex or None, "dirty": bool or None, "reason": why None, else None}.

    `folder` may be inside a work tree (dirty: uncommitted changes to tracked files, or
    untracked files that git does not ignore) or a bare git directory such as a fetched mirror
    (dirty: None, there is no work tree).
    """
    folder = Path(folder)
    if not folder.is_dir():
        return {"commit": None, "dirty": None, "reason": "the folder does not exist"}
    try:
        commit = _git(folder, "rev-parse", "--verify", "HEAD")
        bare = _git(folder, "rev-parse", "--is-bare-repository") == "true"
        dirty = None if bare else bool(_git(folder, "status", "--porcelain"))
    except FileNotFoundError:
        return {"commit": None, "dirty": None, "reason": "git is not installed"}
    except (RuntimeError, subprocess.TimeoutExpired) as error:
        message = str(error)
        for form in {str(folder), str(folder.resolve())}:
            message = message.replace(form, "<folder>")  # git may name it: keep paths out
        return {"commit": None, "dirty": None, "reason": f"not a git checkout ({message})"}
    return {"commit": commit, "dirty": dirty, "reason": None}


def rljax_source() -> dict[str, Any]:
    """The version, git commit and dirtiness of the rljax package that is running.

    The commit is rljax's only where the package folder sits at the top of its git work tree
    (an installed copy inside some other repository reports no commit, with the reason).
    """
    from rljax._version import __version__

    state = git_state(_PACKAGE_DIR)
    if state["commit"] is not None:
        top = Path(_git(_PACKAGE_DIR, "rev-parse", "--show-toplevel")).resolve()
        if top != _PACKAGE_DIR.parent:
            state = {"commit": None, "dirty": None,
                     "reason": "the rljax package is not at the top of a git checkout (installed?)"}
    return {"version": __version__, **state}


def _command_line(argv: Sequence[str]) -> str:
    """argv as a shell line: `python -m NAME` for the module `python -m` ran, a script relative
    to the repository (or by its name: never a local path), a console script by name."""
    words = list(argv[1:])
    program = Path(argv[0]).resolve() if argv else Path("python")
    module = _main_module()
    if module is not None and module[1] == program:  # python -m benchmarks.ppo, python -m rljax
        return shlex.join(["python", "-m", module[0], *words])
    if program.name == "__main__.py":  # python -m package
        return shlex.join(["python", "-m", program.parent.name, *words])
    if program.suffix != ".py":  # a console script such as `rljax`
        return shlex.join([program.name, *words])
    try:
        script = str(program.relative_to(_PACKAGE_DIR.parent))
    except ValueError:
        script = program.name
    return shlex.join(["python", script, *words])


def _main_module() -> tuple[str, Path] | None:
    """(the name `python -m` was given, the file it ran), or None where no module was run so."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    if spec is None or not spec.origin:
        return None
    name = spec.name[: -len(".__main__")] if spec.name.endswith(".__main__") else spec.name
    return name, Path(spec.origin).resolve()


def provenance(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The provenance block of a results file, taken before the measured work.

    argv: the command line (sys.argv). Call `finish(block)` after the work to record the load
    average after it. Keys: `PROVENANCE_FIELDS`; `peers` is empty (a caller that loaded peer
    implementations records them there, by repository and commit).
    """
    machine = machine_info()
    return {
        "command": _command_line(sys.argv if argv is None else argv),
        "date": machine["date"],
        "rljax": rljax_source(),
        "python": machine["python"],
        "versions": machine["versions"],
        "cpu": machine["cpu"],
        "cores": machine["cores"],
        "platform": machine["platform"],
        "devices": machine["devices"],
        "load_average_before": machine["load_average_1_5_15min"],
        "load_average_after": None,
        "peers": {},
    }


def finish(block: dict[str, Any]) -> dict[str, Any]:
    """Record the load average after the measured work into `block` (returned)."""
    block["load_average_after"] = load_average()
    return block
