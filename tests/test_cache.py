"""The persistent compilation cache: where it lives, that it serves a second process, that it
never changes a result, and that a broken cache never breaks a run."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from rljax.runtime import cache
from tests.tiny import tiny_flags

ROOT = Path(__file__).resolve().parents[1]


def test_cache_folder_follows_rljax_cache_dir_then_xdg_then_home(monkeypatch, tmp_path):
    monkeypatch.setenv("RLJAX_CACHE_DIR", str(tmp_path / "mine"))
    assert cache.default_cache_dir() == str(tmp_path / "mine")
    monkeypatch.setenv("RLJAX_CACHE_DIR", "")
    assert cache.default_cache_dir() is None
    monkeypatch.delenv("RLJAX_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.default_cache_dir() == str(tmp_path / "xdg" / "rljax")
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache.default_cache_dir() == str(tmp_path / "home" / ".cache" / "rljax")


def _cli(args, cache_dir, tmp_path, name, fault=None):
    """`python -m rljax ARGS` in a fresh process with RLJAX_CACHE_DIR=cache_dir, counting how
    many times the algorithm's `run` is traced (tests/cli_trace_worker.py, which also injects
    `fault`: 'full' or 'read-only'); (stderr, run dir, traces)."""
    out = tmp_path / name
    env = {**os.environ, "RLJAX_CACHE_DIR": cache_dir, "PYTHONPATH": str(ROOT)}
    if fault:
        env["RLJAX_TEST_CACHE_FAULT"] = fault
    # `import jax` in this (test) process set TF_CPP_MIN_LOG_LEVEL=1 for its children; a user's
    # shell has no such value, and one the user sets is kept
    env.pop("TF_CPP_MIN_LOG_LEVEL", None)
    done = subprocess.run([sys.executable, "-m", "tests.cli_trace_worker", *args, "--out", str(out)],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-2000:]
    *lines, count = done.stderr.rstrip().splitlines()
    assert count.startswith("rljax-test: run traced "), count
    return "\n".join(lines), out, int(count.rsplit(" ", 1)[1])


def _entries(folder):
    """The cache folder's XLA entries and stored lowered programs, by name."""
    stored = folder / cache.LOWERED_FOLDER
    return (sorted(n for n in os.listdir(folder) if n.endswith("-cache")),
            sorted(os.listdir(stored)) if stored.exists() else [])


# tabular Q-learning: the cheapest programs to compile; the cache treats every program alike
TRAIN = ["train", "q_learning", "--seeds", "2", "--eval-episodes", "2", *tiny_flags("q_learning")]


@pytest.fixture(scope="module")
def cold_run(tmp_path_factory):  # module scope: the no-cache test compares against it too
    """One run with an empty cache folder: (cache folder, its entries, stderr, run folder, traces)."""
    tmp_path = tmp_path_factory.mktemp("cold")
    folder = tmp_path / "cache"
    err, out, traces = _cli(TRAIN, str(folder), tmp_path, "cold")
    return folder, _entries(folder), err, out, traces


pytestmark = pytest.mark.xdist_group("cache")  # the cold run, once, on one worker


@pytest.mark.timeout(600)
def test_a_second_process_loads_every_program_then_a_corrupted_cache_warns_once(cold_run, tmp_path):
    """Warm: every program loaded, the training chunks not even traced, no entry written, the
    same bytes. Then every XLA entry corrupted: one warning line and a normal compile of the
    stored chunks (still not traced), the same bytes. (One folder for both: the cache key holds
    the folder's path, so a copied cache would not be read at all.)"""
    folder, (entries, stored), cold_err, cold, cold_traces = cold_run
    assert any(name.startswith("jit_call") for name in entries), entries  # the training chunks
    # one stored lowered program per chunk size (3 iterations in 3 chunks: one size)
    assert cold_traces == 1 and len(stored) == 1 and stored[0].endswith(".jaxexport"), stored
    assert "compiled in" in cold_err and "loaded from the compilation cache" not in cold_err
    warm_err, warm, warm_traces = _cli(TRAIN, str(folder), tmp_path, "warm")
    assert "loaded from the compilation cache" in warm_err and warm_traces == 0
    # nothing traced or compiled anew, so no entry written
    assert _entries(folder) == (entries, stored)
    # XLA:CPU's harmless per-load log lines stay hidden
    assert "cpu_aot_loader" not in warm_err and "Traceback" not in warm_err
    assert (cold / "metrics.csv").read_bytes() == (warm / "metrics.csv").read_bytes()

    for entry in folder.glob("*-cache"):
        entry.write_bytes(b"not an executable")
    err, second, traces = _cli(TRAIN, str(folder), tmp_path, "corrupted")
    warnings = [line for line in err.splitlines() if line.startswith("rljax: warning:")]
    assert len(warnings) == 1 and "compilation cache error" in warnings[0], err
    assert traces == 0
    assert (cold / "metrics.csv").read_bytes() == (second / "metrics.csv").read_bytes()


def test_an_unusable_cache_folder_gives_one_warning_and_no_cache(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(cache, "_warned", False)
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    assert cache.enable_compilation_cache(blocker / "cache") is None
    assert cache.enable_compilation_cache(blocker / "cache") is None
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rljax: warning: compilation cache")
    assert "compiling without it" in err[0]


@pytest.mark.timeout(300)
@pytest.mark.parametrize("fault", ["full", "read-only"])
def test_a_full_or_read_only_cache_folder_warns_once_and_gives_the_cached_runs_result(
        cold_run, tmp_path, fault):
    """A disk that is full (the folder passes the probe, every write of an entry fails) or a
    folder that is read-only (the probe fails): the run ends well, with one warning line, the
    bytes of a run with a working cache, and nothing left in the folder."""
    folder = tmp_path / "cache"
    folder.mkdir()
    err, out, traces = _cli(TRAIN, str(folder), tmp_path, "run", fault=fault)
    warnings = [line for line in err.splitlines() if line.startswith("rljax: warning:")]
    assert len(warnings) == 1, err
    expected = {"full": "No space left on device", "read-only": "is not usable"}[fault]
    assert expected in warnings[0] and "Traceback" not in err, warnings
    assert traces == 1 and _entries(folder) == ([], [])
    assert (out / "metrics.csv").read_bytes() == (cold_run[3] / "metrics.csv").read_bytes()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder anyway")
def test_a_chmod_read_only_cache_folder_gives_one_warning_and_no_cache(tmp_path, capsys,
                                                                      monkeypatch):
    monkeypatch.setattr(cache, "_warned", False)
    folder = tmp_path / "cache"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        assert cache.enable_compilation_cache(folder) is None
    finally:
        folder.chmod(0o700)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not usable" in err[0] and "PermissionError" in err[0], err


@pytest.mark.timeout(300)
def test_no_cache_flag_writes_nothing_and_gives_the_cached_runs_result(cold_run, tmp_path):
    folder = tmp_path / "cache"
    err, out, traces = _cli(["--no-cache", *TRAIN], str(folder), tmp_path, "run")
    assert not folder.exists() and "loaded from the compilation cache" not in err and traces == 1
    assert (out / "metrics.csv").read_bytes() == (cold_run[3] / "metrics.csv").read_bytes()


def test_an_empty_rljax_cache_dir_turns_the_cli_cache_off(monkeypatch):
    """`RLJAX_CACHE_DIR=` (empty) means no cache: the CLI never calls enable_compilation_cache."""
    from rljax import cli

    calls = []
    monkeypatch.setattr(cache, "enable_compilation_cache", lambda *a, **k: calls.append(a))
    monkeypatch.setenv("RLJAX_CACHE_DIR", "")
    assert cli._apply_cache(["train", "ppo"]) == ["train", "ppo"]
    assert calls == []
    monkeypatch.setenv("RLJAX_CACHE_DIR", "/nonexistent/rljax-cache")
    cli._apply_cache(["train", "ppo"])
    assert calls == [()]


def _worker(mode, folder):
    """tests/stored_program_worker.py in a fresh process: (traces, result digest, stderr)."""
    import json

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-m", "tests.stored_program_worker", mode, str(folder)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-2000:]  # a crash (e.g. unbound LAPACK) fails here
    result = json.loads(done.stdout.strip().splitlines()[-1])
    return result["traces"], result["digest"], done.stderr


@pytest.mark.timeout(600)
def test_a_stored_program_is_not_traced_again_and_gives_the_same_bytes(tmp_path):
    """compile_stored: without a cache it traces; with one, the first process traces and stores
    the lowered program, a second one does not trace at all (its QR, from the orthogonal init,
    still runs); a corrupted stored program warns once and is traced and rewritten; every run
    gives the same bytes."""
    traces, uncached, _ = _worker("unit", "")
    assert traces == 1
    folder = tmp_path / "cache"
    assert _worker("unit", folder)[:2] == (1, uncached)
    stored = list((folder / cache.LOWERED_FOLDER).glob("*.jaxexport"))
    assert len(stored) == 1
    assert _worker("unit", folder)[:2] == (0, uncached)
    stored[0].write_bytes(b"not a program")
    traces, result, err = _worker("unit", folder)
    warnings = [line for line in err.splitlines() if line.startswith("rljax: warning:")]
    assert (traces, result) == (1, uncached)
    assert len(warnings) == 1 and "is not usable" in warnings[0], err
    assert _worker("unit", folder)[:2] == (0, uncached)  # rewritten


@pytest.mark.timeout(600)
def test_the_experiment_grid_is_traced_once_per_machine(tmp_path):
    """`rljax reproduce`'s grids: a second process loads each one without tracing train."""
    folder = tmp_path / "cache"
    traces, cold, _ = _worker("grid", folder)
    assert traces >= 1
    assert _worker("grid", folder)[:2] == (0, cold)


def test_the_stored_program_key_changes_with_what_the_program_depends_on(monkeypatch, tmp_path):
    import jax
    import numpy as np

    args = (np.zeros((2, 3), np.float32),)
    before = jax.config.jax_compilation_cache_dir
    try:  # only reads the setting: nothing is compiled while it points at tmp_path
        jax.config.update("jax_compilation_cache_dir", None)
        assert cache.stored_program_path({"a": 1}, args) is None  # no cache, nothing stored
        jax.config.update("jax_compilation_cache_dir", str(tmp_path))
        base = cache.stored_program_path({"a": 1}, args)
        assert base.parent == tmp_path / cache.LOWERED_FOLDER
        assert cache.stored_program_path({"a": 1}, args) == base
        assert cache.stored_program_path({"a": 2}, args) != base
        assert cache.stored_program_path({"a": 1}, (np.zeros((2, 4), np.float32),)) != base
        assert cache.stored_program_path({"a": 1}, (np.zeros((2, 3), np.int32),)) != base
        # numpy float64 is float32 to jax (x64 off): the same program
        assert cache.stored_program_path({"a": 1}, (np.zeros((2, 3)),)) == base
        monkeypatch.setattr(cache, "_source_fingerprint", lambda: "edited source")
        assert cache.stored_program_path({"a": 1}, args) != base
    finally:
        jax.config.update("jax_compilation_cache_dir", before)


def test_rljax_compiles_at_llvm_o2_unless_xla_flags_sets_the_level(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    assert cache.compiler_options() == {"xla_backend_optimization_level": 2}
    monkeypatch.delenv("XLA_FLAGS")
    assert cache.compiler_options() == {"xla_backend_optimization_level": 2}
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_optimization_level=3 --xla_cpu_use_thunk_runtime=true")
    assert cache.compiler_options() == {}


_NOT_AN_OPTION = {"xla_rljax_test_no_such_option": True}


def test_compile_stored_compiles_with_rljax_compiler_options(monkeypatch, tmp_path):
    """Every path of compile_stored hands `compiler_options()` to XLA: an option XLA does not
    know must reach it and be refused, with the cache off and on."""
    import jax
    import jax.numpy as jnp

    def double(x):
        return {"y": x * 2}

    args, spec = (jnp.arange(3.0),), {"program": "tests.test_cache.double"}
    previous = jax.config.jax_compilation_cache_dir
    monkeypatch.setattr(cache, "compiler_options", lambda: dict(_NOT_AN_OPTION))
    try:
        for folder in (None, str(tmp_path)):  # cache off, then on (the stored program's path)
            jax.config.update("jax_compilation_cache_dir", folder)
            with pytest.raises(Exception, match="xla_rljax_test_no_such_option"):
                cache.compile_stored(double, args, spec)
        monkeypatch.undo()
        compiled = cache.compile_stored(double, args, spec)  # the stored program, real options
        assert (tmp_path / cache.LOWERED_FOLDER).is_dir()
        assert jax.device_get(compiled(*args))["y"].tolist() == [0.0, 2.0, 4.0]
    finally:
        jax.config.update("jax_compilation_cache_dir", previous)
