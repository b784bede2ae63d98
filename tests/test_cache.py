"""The persistent compilation cache: where it lives, that it serves a second process, that it
never changes a result, and that a broken cache never breaks a run."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from rljax import cache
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


def _cli(args, cache_dir, tmp_path, name):
    """`python -m rljax ARGS` in a fresh process with RLJAX_CACHE_DIR=cache_dir; (stderr, run dir)."""
    out = tmp_path / name
    env = {**os.environ, "RLJAX_CACHE_DIR": cache_dir, "PYTHONPATH": str(ROOT)}
    # `import jax` in this (test) process set TF_CPP_MIN_LOG_LEVEL=1 for its children; a user's
    # shell has no such value, and one the user sets is kept
    env.pop("TF_CPP_MIN_LOG_LEVEL", None)
    done = subprocess.run([sys.executable, "-m", "rljax", *args, "--out", str(out)], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stderr, out


TRAIN = ["train", "ppo", "--seeds", "2", "--eval-episodes", "2", *tiny_flags("ppo")]


@pytest.mark.timeout(600)
def test_a_second_process_loads_every_program_and_gets_bitwise_the_same_run(tmp_path):
    folder = str(tmp_path / "cache")
    cold_err, cold = _cli(TRAIN, folder, tmp_path, "cold")
    entries = sorted(n for n in os.listdir(folder) if n.endswith("-cache"))
    assert any(name.startswith("jit__lambda") for name in entries), entries  # the training chunks
    assert "compiled in" in cold_err and "loaded from the compilation cache" not in cold_err
    warm_err, warm = _cli(TRAIN, folder, tmp_path, "warm")
    assert "loaded from the compilation cache" in warm_err
    # nothing compiled anew, so no entry written
    assert sorted(n for n in os.listdir(folder) if n.endswith("-cache")) == entries
    off_err, off = _cli(TRAIN, "", tmp_path, "off")
    assert "loaded from the compilation cache" not in off_err
    # XLA:CPU's harmless per-load log lines stay hidden
    assert "cpu_aot_loader" not in warm_err and "Traceback" not in warm_err
    metrics = (cold / "metrics.csv").read_bytes()
    assert metrics == (warm / "metrics.csv").read_bytes() == (off / "metrics.csv").read_bytes()


@pytest.mark.timeout(300)
def test_a_corrupted_cache_gives_one_warning_and_a_normal_run(tmp_path):
    folder = tmp_path / "cache"
    _, first = _cli(TRAIN, str(folder), tmp_path, "first")
    for entry in folder.glob("*-cache"):
        entry.write_bytes(b"not an executable")
    err, second = _cli(TRAIN, str(folder), tmp_path, "second")
    warnings = [line for line in err.splitlines() if line.startswith("rljax: warning:")]
    assert len(warnings) == 1 and "compilation cache error" in warnings[0], err
    assert (first / "metrics.csv").read_bytes() == (second / "metrics.csv").read_bytes()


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
def test_no_cache_flag_and_empty_variable_write_nothing(tmp_path):
    folder = tmp_path / "cache"
    out = tmp_path / "run"
    env = {**os.environ, "RLJAX_CACHE_DIR": str(folder), "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-m", "rljax", "--no-cache", *TRAIN, "--out", str(out),
                           "--no-progress"], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=240)
    assert done.returncode == 0, done.stderr[-2000:]
    assert not folder.exists() and (out / "metrics.csv").is_file()
