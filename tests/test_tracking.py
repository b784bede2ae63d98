"""Experiment tracking (`--log tensorboard,wandb`, `rljax.tools.tracking`): what the trackers
hold is read back (TensorBoard's EventAccumulator, W&B's offline file) and compared with
metrics.csv and summary.json, which are written by other code from the same arrays."""

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from rljax import cli
from rljax.cli.run_folder import read_metrics_csv
from rljax.runtime import checkpoint
from rljax.tools import tracking
from tests import tracking_readers as readers
from tests.tiny import tiny_flags

pytestmark = pytest.mark.timeout(300)

ROOT = Path(__file__).resolve().parents[1]
SUBPROCESS_ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
WANDB_ENV = {"WANDB_MODE": "offline", "WANDB_SILENT": "true", "WANDB_CONSOLE": "off",
             "WANDB_DISABLE_GIT": "true"}
TRACKED = ("tensorboardX", "tensorboard", "wandb")


@pytest.fixture(scope="module")
def offline_wandb():
    with pytest.MonkeyPatch.context() as patch:
        for name, value in WANDB_ENV.items():
            patch.setenv(name, value)
        yield


def train(folder, *extra, algo="ppo", seeds=2):
    env = ["--env", "CartPole-v1"] if algo == "ppo" else []
    return cli.main(["train", algo, *env, "--seeds", str(seeds), "--no-progress", "--eval-episodes", "3",
                     "--out", str(folder), *tiny_flags(algo), *extra])


@pytest.fixture(scope="module")
def tracked_run(tmp_path_factory, offline_wandb):
    folder = tmp_path_factory.mktemp("tracking") / "run"
    assert train(folder, "--log", "tensorboard,wandb") == 0
    return folder


def expected_series(folder):
    """{tag: [(env step, value)]} from metrics.csv: every seed's metric and the mean over seeds."""
    metrics = read_metrics_csv(folder / "metrics.csv")
    steps = metrics["env_steps"][0].astype(int)
    series = {}
    for name, values in metrics.items():
        if name == "env_steps":
            continue
        for s in range(values.shape[0]):
            series[f"seed_{s}/{name}"] = list(zip(steps, values[s]))
        series[f"mean/{name}"] = list(zip(steps, np.nanmean(values, axis=0)))
    return series


def assert_series_equal(got, expected):
    assert sorted(got) == sorted(expected)
    for tag in expected:
        steps, values = zip(*got[tag])
        want_steps, want_values = zip(*expected[tag])
        assert list(steps) == list(want_steps), tag  # every step once, in order
        # TensorBoard keeps float32 (simple_value), the csv float32 values printed in full
        np.testing.assert_allclose(values, np.float32(want_values), rtol=1e-6, err_msg=tag)


def test_event_files_equal_metrics_csv_at_the_same_env_steps(tracked_run):
    got = readers.scalars(tracked_run / "tensorboard")
    summary = json.loads((tracked_run / "summary.json").read_text())
    last = summary["env_steps_total"] // summary["seeds"]
    evaluation = {tag: got.pop(tag) for tag in list(got) if tag.startswith("eval/")}
    assert_series_equal(got, expected_series(tracked_run))
    per_seed = summary["eval_return_per_seed"]
    assert evaluation == {**{f"eval/seed_{s}/return": [(last, pytest.approx(v))] for s, v in enumerate(per_seed)},
                          "eval/mean/return": [(last, pytest.approx(np.mean(per_seed)))]}


def test_wandb_offline_history_holds_the_same_series_and_the_config(tracked_run):
    (run,) = readers.wandb_runs(tracked_run)
    assert run["id"] == (tracked_run / tracking.WANDB_ID_FILE).read_text().strip()
    info = json.loads((tracked_run / "config.json").read_text())
    assert run["config"]["config"] == info["config"] and run["config"]["seeds"] == 2
    rows = [r for r in run["history"] if "mean/episode_return" in r]
    got = {tag: [(r["env_step"], r[tag]) for r in rows] for tag in rows[0] if tag != "env_step"
           and not tag.startswith("_")}
    expected = expected_series(tracked_run)
    assert sorted(got) == sorted(expected)
    for tag in expected:
        assert [s for s, _ in got[tag]] == [s for s, _ in expected[tag]], tag
        # W&B keeps the float64 logged; the csv holds the same float32 numbers
        np.testing.assert_allclose([v for _, v in got[tag]], [v for _, v in expected[tag]], rtol=1e-6)


def test_eval_adds_the_returns_at_the_runs_last_step(tracked_run, capsys):
    assert cli.main(["eval", str(tracked_run), "--episodes", "2", "--log", "tensorboard"]) == 0
    printed = capsys.readouterr().out
    per_seed = [float(v) for v in re.findall(r"seed \d: mean return (\S+) over", printed)]
    got = readers.scalars(tracked_run / "tensorboard")
    last = expected_series(tracked_run)["mean/episode_return"][-1][0]
    for s, value in enumerate(per_seed):
        # the training run's own evaluation, then this one, at the same step
        assert got[f"eval/seed_{s}/return"][-1] == (last, pytest.approx(value, abs=0.005))
    assert len(got["eval/mean/return"]) == 2


def test_render_sends_the_gif_to_wandb_and_tensorboard(tracked_run, tmp_path):
    gif = tmp_path / "episode.gif"
    assert cli.main(["render", str(tracked_run), "--out", str(gif), "--log", "tensorboard,wandb"]) == 0
    assert readers.images(tracked_run / "tensorboard")["episode/seed_0"] == [gif.read_bytes()]
    runs = readers.wandb_runs(tracked_run)
    assert len({r["id"] for r in runs}) == 1  # the training run, continued
    uploaded = [f for r in runs for f in r["files"] if f.endswith(".gif")]
    assert uploaded, runs[-1]["files"]
    media = list(tracked_run.glob("wandb/offline-run-*/files/" + uploaded[0]))
    assert media and media[0].read_bytes() == gif.read_bytes()


def test_an_interrupted_run_leaves_readable_events_and_resume_continues_them(tmp_path, monkeypatch,
                                                                            offline_wandb):
    real_save = checkpoint.save
    saves = []

    def save_then_interrupt(*args, **kwargs):
        real_save(*args, **kwargs)
        saves.append(kwargs["extra"]["iterations"])
        if len(saves) == 1:
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C: the run stops after this checkpoint

    monkeypatch.setattr(checkpoint, "save", save_then_interrupt)
    closed = []
    real_close = tracking.TensorBoardLogger.close
    monkeypatch.setattr(tracking.TensorBoardLogger, "close",
                        lambda self: (closed.append(self.path), real_close(self)))
    folder = tmp_path / "cut"
    assert train(folder, "--log", "tensorboard,wandb", algo="q_learning") == 130
    # closed (flushed) by the run itself on the signal, not left to the garbage collector
    assert [path.parent for path in closed] == [folder / "tensorboard"]
    done = saves[-1]
    steps_per_iteration = 2 * 10  # tiny q_learning: 2 envs x 10 steps
    events = readers.scalars(folder / "tensorboard")
    assert [s for s, _ in events["seed_0/episode_return"]] == [
        steps_per_iteration * (i + 1) for i in range(done)]
    # what a run killed between checkpoints leaves: events past the checkpoint, which the
    # resumed run writes again
    orphan = tracking.TensorBoardLogger(folder / "tensorboard")
    orphan.log_scalars(steps_per_iteration * (done + 1), {"seed_0/episode_return": 999.0})
    orphan.close()
    monkeypatch.setattr(checkpoint, "save", real_save)
    assert cli.main(["resume", str(folder), "--no-progress"]) == 0  # with the run's own --log
    assert_series_equal({k: v for k, v in readers.scalars(folder / "tensorboard").items()
                         if not k.startswith("eval/")}, expected_series(folder))
    # W&B: the resumed process continues the same run id, from the step after the checkpoint
    first, second = readers.wandb_runs(folder)
    assert first["id"] == second["id"]
    steps = [r["env_step"] for run in (first, second) for r in run["history"] if "mean/episode_return" in r]
    assert steps == [s for s, _ in expected_series(folder)["mean/episode_return"]]


def test_a_restarted_writer_with_purge_step_replaces_the_later_steps(tmp_path):
    first = tracking.TensorBoardLogger(tmp_path)
    for step in range(1, 6):
        first.log_scalars(step, {"x": step})
    first.close()
    second = tracking.TensorBoardLogger(tmp_path, purge_step=4)
    for step in (4, 5, 6):
        second.log_scalars(step, {"x": 10 * step})
    second.close()
    assert readers.scalars(tmp_path) == {"x": [(1, 1.0), (2, 2.0), (3, 3.0), (4, 40.0), (5, 50.0), (6, 60.0)]}


def test_sweep_members_are_series_naming_the_grid_values_and_a_wandb_group(tmp_path, offline_wandb):
    folder = tmp_path / "sweep"
    argv = ["sweep", "q_learning", "--seeds", "2", "--eval-episodes", "2", "--out", str(folder),
            *tiny_flags("q_learning"), "--grid", "learning_rate=0.1,0.5", "--log", "tensorboard,wandb"]
    assert cli.main(argv) == 0
    runs = readers.wandb_runs(folder)
    assert sorted(r["name"] for r in runs) == ["learning_rate=0.1", "learning_rate=0.5"]
    assert {r["group"] for r in runs} == {folder.name}
    for i, rate in enumerate(("0.1", "0.5")):
        metrics = read_metrics_csv(folder / f"metrics_{i}.csv")
        got = readers.scalars(folder / "tensorboard" / f"point_{i}")
        steps = metrics["env_steps"][0].astype(int)
        for s in range(2):
            tag = f"learning_rate={rate}/seed_{s}/td_error"
            assert [t for t, _ in got[tag]] == list(steps)
            np.testing.assert_allclose([v for _, v in got[tag]], np.float32(metrics["td_error"][s]), rtol=1e-6)
        (run,) = [r for r in runs if r["name"] == f"learning_rate={rate}"]
        assert run["config"]["learning_rate"] == float(rate)


def test_logging_compiles_nothing_more(tmp_path):
    """A run with --log after the same run without it: the same number of XLA compiles (the
    logging is host work on the chunk's metrics, no program of its own, no retrace)."""
    def compiles(*extra, name):
        events = []
        listener = lambda event, *_, **__: events.append(event)  # noqa: E731
        jax.monitoring.register_event_duration_secs_listener(listener)
        try:
            assert train(tmp_path / name, *extra, algo="q_learning") == 0
        finally:
            jax.monitoring.unregister_event_duration_listener(listener)
        return sum(e == "/jax/core/compile/backend_compile_duration" for e in events)

    compiles(name="warm")
    baseline = compiles(name="plain")
    assert compiles("--log", "tensorboard", name="logged") == baseline


IMPORTED = (f"import sys\nfrom rljax import cli\nstatus = cli.main(sys.argv[1:])\n"
            f"print(status, sorted(m for m in sys.modules if m.split('.')[0] in {TRACKED!r}))")


def test_without_log_no_tracking_package_is_imported(tmp_path):
    argv = ["train", "q_learning", "--no-progress", "--eval-episodes", "1", "--out", str(tmp_path / "run"),
            *tiny_flags("q_learning")]
    # the suite's shared compilation cache (tests/conftest.py): the child loads what others compiled
    cached = {**SUBPROCESS_ENV, "RLJAX_CACHE_DIR": os.environ.get("RLJAX_TEST_SUITE_CACHE", "")}
    result = subprocess.run([sys.executable, "-c", IMPORTED, *argv], capture_output=True, text=True,
                            timeout=240, env=cached)
    assert result.stdout.strip().splitlines()[-1] == "0 []", result.stderr


BLOCKED = "import sys\nsys.modules[{name!r}] = None\n" + IMPORTED


@pytest.mark.parametrize("log,backend,package", [("wandb", "wandb", "wandb"),
                                                 ("tensorboard,wandb", "tensorboard", "tensorboardX")])
def test_a_missing_package_is_one_line_naming_the_extra_before_anything_compiles(tmp_path, log, backend, package):
    out = tmp_path / "run"
    result = subprocess.run([sys.executable, "-c", BLOCKED.format(name=package), "train", "q_learning",
                             "--out", str(out), "--log", log], capture_output=True, text=True,
                            timeout=120, env=SUBPROCESS_ENV)
    assert result.stdout.strip().startswith("2 "), result.stderr
    assert result.stderr.strip().splitlines() == [
        f"rljax: error: rljax train q_learning: --log {backend} needs the {package} package: "
        f"pip install 'rljax[{backend}]'"]
    assert not out.exists()  # refused before the run folder, and so before any compile


def test_an_unknown_backend_names_the_allowed_values(tmp_path, capsys):
    assert cli.main(["train", "q_learning", "--out", str(tmp_path / "run"), "--log", "tensorbord"]) == 2
    assert "allowed values are tensorboard, wandb" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()
    with pytest.raises(ValueError, match="allowed values are tensorboard, wandb"):
        tracking.parse_log("tensorboard,")


def test_the_python_hook_example_in_the_docs_runs_and_logs_every_seed(tmp_path, monkeypatch):
    text = (ROOT / "docs" / "cli.md").read_text()
    (example,) = re.findall(r"<!-- python-hook-example -->\n```python\n(.*?)```", text, re.S)
    assert len(example.strip().splitlines()) <= 9
    monkeypatch.chdir(tmp_path)
    scope = {}
    exec(compile(example, "docs/cli.md", "exec"), scope)
    _, metrics = scope["state"], scope["metrics"]  # the example's own results, [seeds, iterations]
    got = readers.scalars(tmp_path / "runs" / "python")
    steps = np.asarray(metrics["env_steps"][0])
    returns = np.asarray(metrics["episode_return"])
    for s in range(returns.shape[0]):
        assert [t for t, _ in got[f"seed_{s}/episode_return"]] == list(steps)
        np.testing.assert_allclose([v for _, v in got[f"seed_{s}/episode_return"]], returns[s], rtol=1e-6)
    np.testing.assert_allclose([v for _, v in got["mean/episode_return"]], returns.mean(axis=0), rtol=1e-6)


class Recorder:
    """A Logger that keeps every call."""

    def __init__(self):
        self.rows = []

    def log_scalars(self, step, scalars):
        self.rows.append((step, dict(scalars)))


def test_log_metrics_means_the_finite_seeds_and_skips_padded_iterations():
    # 2 seeds x 3 iterations; seed 1 has no finished episode at iteration 0 (NaN), and the
    # last iteration is a sweep's padding (env_steps NaN)
    metrics = {"env_steps": np.array([[4.0, 8.0, np.nan], [4.0, 8.0, np.nan]]),
               "episode_return": np.array([[1.0, 3.0, np.nan], [np.nan, 5.0, np.nan]]),
               "diverged": np.array([[False, False, False], [False, True, True]])}
    recorder = Recorder()
    assert tracking.log_metrics(recorder, metrics, prefix="lr=0.1/") == 2
    (s0, first), (s1, second) = recorder.rows
    assert (s0, s1) == (4, 8)
    assert first["lr=0.1/seed_0/episode_return"] == 1.0 and np.isnan(first["lr=0.1/seed_1/episode_return"])
    assert first["lr=0.1/mean/episode_return"] == 1.0  # the one finite seed
    assert second["lr=0.1/mean/episode_return"] == 4.0 and second["lr=0.1/mean/diverged"] == 0.5
    assert "lr=0.1/seed_0/env_steps" not in first  # the step axis, not a series
