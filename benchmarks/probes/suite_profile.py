"""Where the test suite's time goes: jax's compile pipeline, summed over every test process.

Runs README's test command (`pytest -n auto`) with this module as a pytest plugin in every
process it starts (the xdist workers and the child that runs the `bitwise_across_programs`
tests): jax's monitoring events give, per process and per test, the seconds spent tracing
(`jaxpr_trace_duration`), lowering to MLIR (`jaxpr_to_mlir_module_duration`) and in XLA's
compile (`backend_compile_duration`), with the compile requests and the shared compilation
cache's hits and misses (tests/conftest.py), and the seconds of Python's garbage collector. Beside them, pytest's own durations give each
test's wall time. Writes results/probes/suite_profile.json: the totals, the slowest tests with
their compile seconds, and the compile seconds by test module.

    python -m benchmarks.probes.suite_profile                 # the whole suite
    python -m benchmarks.probes.suite_profile tests/test_ppo.py   # pytest arguments in place of tests/

The listeners cost a little; the suite's time without them is README's command timed alone.
"""

from __future__ import annotations

import collections
import gc
import json
import os
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ElementTree
from pathlib import Path


OUTPUT_VAR = "RLJAX_SUITE_PROFILE_DIR"
PIPELINE = {
    "trace_s": "/jax/core/compile/jaxpr_trace_duration",
    "lower_s": "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "xla_compile_s": "/jax/core/compile/backend_compile_duration",
}
EVENTS = {
    "compile_requests": "/jax/compilation_cache/compile_requests_use_cache",
    "cache_hits": "/jax/compilation_cache/cache_hits",
    "cache_misses": "/jax/compilation_cache/cache_misses",
}
GC_KEY = "gc_s"  # the collector's seconds, under the same names as jax's durations
RESULT_NAME = "suite_profile.json"  # in results/probes/

# --- the plugin: loaded in every test process through PYTEST_PLUGINS ----------------------------

_seconds: dict[str, float] = collections.defaultdict(float)
_counts: collections.Counter = collections.Counter()
_per_test: dict[str, dict[str, float]] = collections.defaultdict(lambda: collections.defaultdict(float))
_current = {"test": None}


def _on_duration(name: str, seconds: float, **_) -> None:
    _seconds[name] += seconds
    if _current["test"] is not None:
        _per_test[_current["test"]][name] += seconds


def _on_event(name: str, **_) -> None:
    _counts[name] += 1


_gc_started = {"at": 0.0}


def _on_collection(phase: str, info: dict) -> None:
    if phase == "start":
        _gc_started["at"] = time.perf_counter()
    else:
        _on_duration(GC_KEY, time.perf_counter() - _gc_started["at"])


if OUTPUT_VAR in os.environ:  # only in the processes the profile starts
    import jax.monitoring

    jax.monitoring.register_event_duration_secs_listener(_on_duration)
    jax.monitoring.register_event_listener(_on_event)
    gc.callbacks.append(_on_collection)


def pytest_runtest_setup(item):
    _current["test"] = item.nodeid


def pytest_sessionfinish(session, exitstatus):
    if OUTPUT_VAR not in os.environ:
        return
    name = os.environ.get("PYTEST_XDIST_WORKER", "main")
    if "RLJAX_TEST_CHILD_REPORT" in os.environ:
        name += "-child"
    path = Path(os.environ[OUTPUT_VAR]) / f"{name}-{os.getpid()}.json"
    path.write_text(json.dumps({"seconds": _seconds, "counts": _counts, "per_test": _per_test}))


# --- the run and its summary --------------------------------------------------------------------


def summarise(folder: Path, junit: Path) -> dict:
    """The totals over every process's record in `folder`, and per test and module."""
    seconds: dict[str, float] = collections.defaultdict(float)
    counts: collections.Counter = collections.Counter()
    per_test: dict[str, dict[str, float]] = collections.defaultdict(lambda: collections.defaultdict(float))
    processes = []
    for record_path in sorted(folder.glob("*.json")):
        record = json.loads(record_path.read_text())
        processes.append(record_path.stem.rsplit("-", 1)[0])
        for key, value in record["seconds"].items():
            seconds[key] += value
        counts.update(record["counts"])
        for test, values in record["per_test"].items():
            for key, value in values.items():
                per_test[test][key] += value
    wall = {}
    for case in ElementTree.parse(junit).iter("testcase"):
        test = case.get("classname").replace(".", "/") + ".py::" + case.get("name")
        wall[test] = float(case.get("time"))
    compile_of = {test: sum(values.get(event, 0.0) for event in PIPELINE.values())
                  for test, values in per_test.items()}
    by_module: dict[str, float] = collections.defaultdict(float)
    for test, value in compile_of.items():
        by_module[test.split("::")[0]] += value
    slowest = sorted(wall, key=wall.get, reverse=True)[:25]
    return {
        "processes": processes,
        "tests": len(wall),
        "test_seconds": round(sum(wall.values()), 1),
        **{key: round(seconds[event], 1) for key, event in PIPELINE.items()},
        GC_KEY: round(seconds[GC_KEY], 1),
        **{key: counts[event] for key, event in EVENTS.items()},
        "slowest_tests": [{"test": test, "wall_s": round(wall[test], 1),
                           "compile_s": round(compile_of.get(test, 0.0), 1)} for test in slowest],
        "compile_s_by_module": {module: round(value, 1) for module, value in
                                sorted(by_module.items(), key=lambda item: -item[1])},
    }


def main(argv: list[str] | None = None) -> int:
    # here, not at the top: the test processes load this module as a plugin and nothing else
    from benchmarks._common import PROBE_RESULTS_DIR, finish, provenance, write_json

    pytest_args = list(sys.argv[1:] if argv is None else argv)
    block = provenance()
    root = Path(__file__).resolve().parents[2]
    with tempfile.TemporaryDirectory(prefix="rljax-suite-profile-") as folder:
        junit = Path(folder) / "junit.xml"
        records = Path(folder) / "records"
        records.mkdir()
        env = dict(os.environ, **{OUTPUT_VAR: str(records), "PYTEST_PLUGINS": "benchmarks.probes.suite_profile",
                                  "PYTHONPATH": os.pathsep.join(
                                      p for p in (str(root), os.environ.get("PYTHONPATH")) if p)})
        command = [sys.executable, "-m", "pytest", "-n", "auto", "-q", "-p", "no:cacheprovider",
                   f"--junitxml={junit}", *pytest_args]
        start = time.perf_counter()
        run = subprocess.run(command, cwd=root, env=env)
        wall_s = time.perf_counter() - start
        summary = summarise(records, junit)
    result = {"provenance": finish(block), "pytest_args": pytest_args, "returncode": run.returncode,
              "wall_s": round(wall_s, 1), **summary}
    write_json(PROBE_RESULTS_DIR / RESULT_NAME, result)
    pipeline = sum(summary[key] for key in PIPELINE)
    print(f"{summary['tests']} tests, {result['wall_s']} s wall, {summary['test_seconds']} test-seconds; "
          f"tracing {summary['trace_s']} s + lowering {summary['lower_s']} s + XLA {summary['xla_compile_s']} s "
          f"= {pipeline:.1f} s; {summary['compile_requests']} compile requests, "
          f"{summary['cache_hits']} cache hits; garbage collector {summary[GC_KEY]} s. Wrote {PROBE_RESULTS_DIR / RESULT_NAME}")
    return run.returncode


if __name__ == "__main__":
    sys.exit(main())
