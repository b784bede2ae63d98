"""Suite-wide settings.

- In-process CLI calls never touch the user's compilation cache.
- XLA's LLVM backend compiles at -O0. The suite compiles several hundred small programs and
  spends most of its time in XLA; -O0 halves each compile (PPO's tiny config on a 2-core EPYC:
  6.1 s -> 3.3 s) and leaves the HLO (what is computed) as it is. Floats can differ from a default
  build in their last bits (vectorised reductions), so every test compares runs made under the
  same flags: subprocesses inherit XLA_FLAGS.
- XLA's legacy (pre-MLIR) fusion emitters, `--xla_cpu_use_fusion_emitters=false`, cut each compile
  again by 2-3x (tiny PPO / DQN / REINFORCE at -O0 on the 2-core EPYC: 3.5 / 1.8 / 2.4 s ->
  1.3 / 0.8 / 1.0 s), and the whole suite from 7 min 16 s to 4 min 38 s there. But under them
  floats depend on how a program is built: a DQN run with and without a progress callback ends
  with one output-layer bias 1 ulp apart (the one leaf that differs; its gradient is a sum over
  the batch). Under the emitters users run (the fusion emitters) the bits hold. So a test that
  asserts that two differently built programs give the same bits (chunked = whole, callback =
  none, sharded = one device, resumed = uninterrupted) is marked `bitwise_across_programs`: the
  suite runs them all in one child pytest process under the fusion emitters and reports them
  here test by test.
- After each test, everything alive is moved out of the garbage collector's reach
  (`gc.freeze`): a test process keeps jax's caches of every program it built, and Python's full
  collections, which walk every live object, took 5.4 of 133 s in one process running
  tests/test_ppo.py and tests/test_normalize.py (`-n 0`, timed through `gc.callbacks`); frozen,
  0.5 s. benchmarks.probes.suite_profile records the collector's time in every test process.
- `RLJAX_TEST_XLA_OPT=default pytest` runs the whole suite in-process with XLA's default flags.
"""

import gc
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

# The CLI turns the persistent compilation cache on by default; tests that want it set their own.
os.environ["RLJAX_CACHE_DIR"] = ""

_OPT_FLAG = "--xla_backend_optimization_level"
_LEGACY_EMITTERS = "--xla_cpu_use_fusion_emitters=false"
_EMITTERS_FLAG = "--xla_cpu_use_fusion_emitters"
# Set in the child process that runs the `bitwise_across_programs` tests: the fusion emitters,
# and where to write its reports.
_CHILD_REPORT_VAR = "RLJAX_TEST_CHILD_REPORT"
_IN_CHILD = _CHILD_REPORT_VAR in os.environ


def _add_xla_flag(flag: str, name: str) -> None:
    if name not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {flag}".strip()


if os.environ.get("RLJAX_TEST_XLA_OPT") != "default":
    _add_xla_flag(f"{_OPT_FLAG}=0", _OPT_FLAG)
    if not _IN_CHILD:
        _add_xla_flag(_LEGACY_EMITTERS, _EMITTERS_FLAG)
# Whether marked tests must leave this process: only when it runs the legacy emitters we set.
_DELEGATE = _LEGACY_EMITTERS in os.environ.get("XLA_FLAGS", "").split()

# One compilation cache for the whole run, shared by the xdist workers: many tests build the
# same small programs (the same tiny config in several modules, and on both workers), and a
# program compiled once is loaded from then on. The process that starts the run makes the folder
# (workers and children inherit the variable) and deletes it at the end;
# `RLJAX_TEST_SUITE_CACHE=` turns it off. Results are bitwise the same with and without the cache
# (tests/test_cache.py).
_SUITE_CACHE_VAR = "RLJAX_TEST_SUITE_CACHE"
_OWNED_CACHE = None
if _SUITE_CACHE_VAR not in os.environ:
    _OWNED_CACHE = os.environ[_SUITE_CACHE_VAR] = tempfile.mkdtemp(prefix="rljax-suite-cache-")
if os.environ[_SUITE_CACHE_VAR]:
    from rljax.runtime.cache import enable_compilation_cache

    enable_compilation_cache(os.environ[_SUITE_CACHE_VAR])


def pytest_configure(config):
    config.addinivalue_line(
        "markers",
        "bitwise_across_programs: asserts that two differently built programs give the same bits; "
        "runs under XLA's fusion emitters (in a child process when the suite uses the legacy ones)",
    )


def pytest_runtest_teardown(item, nextitem):
    # What the test left alive (mostly jax's caches) is no longer walked by each full collection;
    # garbage it leaves in cycles stays (the suite's processes are short-lived).
    gc.freeze()


def pytest_unconfigure(config):
    if _OWNED_CACHE is not None:
        shutil.rmtree(_OWNED_CACHE, ignore_errors=True)


# --- the child that runs `bitwise_across_programs` tests under the fusion emitters -------------

_CHILD_REPORTS: list[dict] = []


def pytest_runtest_logreport(report):
    if _IN_CHILD:
        _CHILD_REPORTS.append(
            {"nodeid": report.nodeid, "when": report.when, "outcome": report.outcome,
             "longrepr": report.longreprtext if report.outcome != "passed" else ""}
        )


def pytest_sessionfinish(session, exitstatus):
    if _IN_CHILD:
        with open(os.environ[_CHILD_REPORT_VAR], "w") as f:
            json.dump(_CHILD_REPORTS, f)


class ChildTestFailed(Exception):
    """A test that failed in the child process; its message is the child's report."""


class RunInChild(pytest.Item):
    """A `bitwise_across_programs` test, run in a child pytest process under the fusion emitters.

    They form one xdist group: the first to run starts one child for every selected marked test
    (one start-up, and a module's programs compiled once); each then reports its own outcome
    from the child's reports.
    """

    def __init__(self, *, test_nodeid: str, **kwargs):
        super().__init__(**kwargs)
        self.test_nodeid = test_nodeid

    def runtest(self):
        result = _child_results(self)[self.test_nodeid]
        if result["outcome"] == "failed":
            raise ChildTestFailed(result["longrepr"])
        if result["outcome"] == "skipped":
            pytest.skip(result["longrepr"])

    def repr_failure(self, excinfo):
        if isinstance(excinfo.value, ChildTestFailed):
            return f"(run in a child process under XLA's fusion emitters)\n{excinfo.value}"
        return super().repr_failure(excinfo)

    def reportinfo(self):
        return self.path, None, self.name

    def iter_markers_with_node(self, name=None):
        # Only its own xdist group: a module's group is for the fixtures this item does not use,
        # and would split the children (pytest-xdist joins every group name an item inherits).
        for node, mark in super().iter_markers_with_node(name):
            if mark.name != "xdist_group" or node is self:
                yield node, mark


_CHILD_RESULTS: dict[str, dict] = {}


def _child_results(item: RunInChild) -> dict[str, dict]:
    if item.test_nodeid in _CHILD_RESULTS:
        return _CHILD_RESULTS
    nodeids = [i.test_nodeid for i in item.session.items
               if isinstance(i, RunInChild) and i.test_nodeid not in _CHILD_RESULTS]
    env = dict(os.environ)
    env["XLA_FLAGS"] = " ".join(f for f in env["XLA_FLAGS"].split() if f != _LEGACY_EMITTERS)
    with tempfile.TemporaryDirectory(prefix="rljax-child-") as folder:
        env[_CHILD_REPORT_VAR] = report_path = os.path.join(folder, "reports.json")
        # -n 0: the child runs its tests itself (pytest-xdist's option, where it is installed)
        serial = ["-n", "0"] if importlib.util.find_spec("xdist") else []
        command = [sys.executable, "-m", "pytest", *serial, "-p", "no:cacheprovider", "-q",
                   "--no-header", *nodeids]
        try:
            run = subprocess.run(command, cwd=item.config.rootpath, env=env, capture_output=True,
                                 text=True, timeout=300 * len(nodeids) - 10)
            output = run.stdout + run.stderr
        except subprocess.TimeoutExpired as error:
            output = f"timed out after {error.timeout} s\n{error.stdout or ''}"
        reports = json.loads(Path(report_path).read_text()) if os.path.exists(report_path) else []
    for nodeid in nodeids:
        mine = [r for r in reports if r["nodeid"] == nodeid]
        failed = [r for r in mine if r["outcome"] == "failed"]
        skipped = [r for r in mine if r["outcome"] == "skipped"]
        if failed:
            _CHILD_RESULTS[nodeid] = {"outcome": "failed",
                                      "longrepr": "\n".join(r["longrepr"] for r in failed)}
        elif skipped:
            _CHILD_RESULTS[nodeid] = {"outcome": "skipped", "longrepr": skipped[0]["longrepr"]}
        elif any(r["when"] == "call" and r["outcome"] == "passed" for r in mine):
            _CHILD_RESULTS[nodeid] = {"outcome": "passed", "longrepr": ""}
        else:
            _CHILD_RESULTS[nodeid] = {"outcome": "failed",
                                      "longrepr": f"the child did not run it:\n{output[-4000:]}"}
    return _CHILD_RESULTS


def pytest_collection_modifyitems(session, config, items):
    if not _DELEGATE:
        return
    marked = [index for index, item in enumerate(items)
              if item.get_closest_marker("bitwise_across_programs") is not None]
    for index in marked:
        item = items[index]
        child = RunInChild.from_parent(item.parent, name=item.name, test_nodeid=item.nodeid)
        child.add_marker(pytest.mark.bitwise_across_programs)  # `-m` selects it as before
        child.add_marker(pytest.mark.xdist_group("bitwise_across_programs"))
        child.add_marker(pytest.mark.timeout(300 * len(marked)))  # the first waits for them all
        items[index] = child
