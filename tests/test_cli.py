"""The `rljax` command line end to end with tiny configs in a temporary folder."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import chex
import jax
import numpy as np
import pytest
from PIL import Image

from rljax import cli
from rljax.runtime import checkpoint, engine
from rljax.runtime import sweep as sweep_lib
from rljax.algos import ppo, q_learning
from tests.tiny import tiny_config, tiny_flags

pytestmark = pytest.mark.timeout(300)


def train(tmp_path, *extra, name="run", algo="ppo"):
    out = tmp_path / name
    env = ["--env", "CartPole-v1"] if algo == "ppo" else []
    argv = ["train", algo, *env, "--seeds", "2", "--no-progress",
            "--eval-episodes", "3", "--out", str(out), *tiny_flags(algo), *extra]
    return cli.main(argv), out


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    status, out = train(tmp_path_factory.mktemp("cli"))
    assert status == 0
    return out


def test_train_writes_the_run_folder(run_folder, capsys):
    for name in ("config.json", "metrics.csv", "checkpoint.msgpack", "summary.json", "status.json"):
        assert (run_folder / name).is_file(), name
    status = json.loads((run_folder / "status.json").read_text())
    num_iterations = tiny_config("ppo").num_iterations
    assert status["complete"] is True and status["iterations_done"] == status["iterations_total"] == num_iterations
    info = json.loads((run_folder / "config.json").read_text())
    assert info["algo"] == "ppo" and info["seeds"] == 2 and info["config"]["num_envs"] == 2
    summary = json.loads((run_folder / "summary.json").read_text())
    assert len(summary["eval_return_per_seed"]) == 2
    assert summary["machine"]["versions"]["jax"] == jax.__version__
    config = tiny_config("ppo")
    assert summary["env_steps_total"] == 2 * config.num_iterations * config.steps_per_iteration
    assert summary["env_steps_per_s"] == pytest.approx(summary["env_steps_total"] / summary["run_s"])
    rows = (run_folder / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("seed,iteration,")
    assert len(rows) == 1 + 2 * tiny_config("ppo").num_iterations


def test_train_refuses_to_overwrite_a_run(run_folder, capsys):
    before = (run_folder / "checkpoint.msgpack").read_bytes()
    status = cli.main(["train", "ppo", "--out", str(run_folder), "--no-progress", *tiny_flags("ppo")])
    assert status == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert (run_folder / "checkpoint.msgpack").read_bytes() == before


def test_train_overwrites_only_with_the_flag(tmp_path):
    # the run-folder logic is the same for every algorithm: Q-learning compiles fastest
    status, out = train(tmp_path, algo="q_learning")
    assert status == 0
    assert train(tmp_path, algo="q_learning")[0] == 2
    status, out = train(tmp_path, "--overwrite", algo="q_learning")
    assert status == 0 and (out / "summary.json").is_file()


def test_eval_prints_every_seed(run_folder, capsys):
    assert cli.main(["eval", str(run_folder), "--episodes", "4"]) == 0
    out = capsys.readouterr().out
    assert "seed 0:" in out and "seed 1:" in out and "IQM" in out


def test_render_writes_a_gif(run_folder, tmp_path, capsys):
    gif = tmp_path / "cartpole.gif"
    assert cli.main(["render", str(run_folder), "--out", str(gif)]) == 0
    with Image.open(gif) as image:
        assert image.size == (600, 400) and image.n_frames >= 2
    assert cli.main(["render", str(run_folder), "--out", str(gif)]) == 2


def test_plot_writes_curves_of_several_runs(run_folder, tmp_path):
    png = tmp_path / "curves.png"
    assert cli.main(["plot", str(run_folder), str(run_folder), "--out", str(png)]) == 0
    with Image.open(png) as image:
        assert image.size == (700, 450)  # plotting.learning_curves: 7 x 4.5 in at 100 dpi
        pixels = np.asarray(image.convert("RGB")).astype(int)
    # one line per run, in matplotlib's first two colours (tab:blue, tab:orange)
    for colour in [(31, 119, 180), (255, 127, 14)]:
        assert (np.abs(pixels - colour).max(axis=-1) <= 10).sum() > 20, colour


def test_plot_objective(tmp_path):
    png = tmp_path / "clip.png"
    assert cli.main(["plot-objective", "--out", str(png), "--epsilon", "0.3"]) == 0
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize(
    "argv, message",
    [
        (["train", "a2c"], "unknown algorithm 'a2c'"),
        (["train", "ppo", "--env", "Pong-v9"], "env_id"),
        (["train", "ppo", "--learnin-rate", "0.1"], "unknown option --learnin-rate"),
        (["train", "ppo", "--gamma", "2.0"], "gamma"),
        (["train", "ppo", "--num-envs", "many"], "expects int"),
        (["eval", "/nonexistent/run"], "not an rljax run folder"),
        (["frobnicate"], "unknown command"),
    ],
)
def test_bad_input_prints_one_line_and_exits_2(argv, message, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert message in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


@pytest.mark.bitwise_across_programs
def test_progress_reports_a_compiling_phase_then_plain_lines_and_leaves_results_unchanged():
    import io

    # tabular Q-learning, the cheapest programs: the bar is the same for every algorithm, and
    # each algorithm's own tests check that a progress callback changes none of its results
    config = tiny_config("q_learning", total_timesteps=2 * 10 * 10)
    assert config.num_iterations == 10
    keys = jax.random.split(jax.random.key(0), 2)
    stream = io.StringIO()  # not a terminal: plain lines, no carriage returns
    total = config.num_iterations * config.steps_per_iteration * 2
    progress = cli.Progress(total, 2, stream=stream)
    _, with_bar, compile_s, run_s = engine.train_seeds(q_learning, config, keys, progress=progress)
    progress.close()
    _, without, _, _ = engine.train_seeds(q_learning, config, keys, target_chunks=1)
    lines = stream.getvalue().splitlines()
    assert lines[0] == "compiling..." and lines[1].startswith("compiled in ")
    assert "\r" not in stream.getvalue()
    assert [line.split("%")[0].strip() for line in lines[2:]] == [str(p) for p in range(10, 101, 10)]
    assert lines[-1].startswith(f"100% {total:,}/{total:,} env steps (all 2 seeds)")
    # the rate shown last is the summary's: all seeds' steps over the running time
    assert f"{total / run_s:,.0f} steps/s" in lines[-1]
    chex.assert_trees_all_equal(jax.tree.map(np.asarray, dict(with_bar)),
                                jax.tree.map(np.asarray, dict(without)))


def test_progress_on_a_terminal_redraws_the_compiling_time(monkeypatch):
    import io

    stream = io.StringIO()
    progress = cli.Progress(100, 1, stream=stream, tty=True, refresh_s=0.01)
    result, seconds, cached = progress.compiling(lambda: time.sleep(0.1) or "done")
    assert result == "done" and not cached and seconds >= 0.1
    text = stream.getvalue()
    assert text.count("\rcompiling... ") >= 2 and "compiled in 0." in text


def test_interrupted_chunked_run_resumes_to_the_same_result(tmp_path, monkeypatch):
    config_flags = ["--total-timesteps", str(2 * 10 * 4)]
    status, whole = train(tmp_path, "--chunks", "2", *config_flags, name="whole", algo="q_learning")
    assert status == 0

    real_save = checkpoint.save

    def save_then_stop(*args, **kwargs):
        real_save(*args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(checkpoint, "save", save_then_stop)
    status, cut = train(tmp_path, "--chunks", "2", *config_flags, name="cut", algo="q_learning")
    assert status == 130 and (cut / "checkpoint.msgpack").is_file()
    assert not (cut / "metrics.csv").exists()
    monkeypatch.setattr(checkpoint, "save", real_save)
    assert cli.main(["resume", str(cut), "--no-progress"]) == 0
    assert (cut / "metrics.csv").read_text() == (whole / "metrics.csv").read_text()


@pytest.mark.parametrize("algo_name", ["reinforce", "dqn", "q_learning", "sac", "td3"])
def test_every_algorithm_trains_and_evaluates_from_the_command_line(algo_name, tmp_path, capsys):
    out = tmp_path / algo_name
    argv = ["train", algo_name, "--seeds", "2", "--no-progress", "--eval-episodes", "2",
            "--out", str(out), *tiny_flags(algo_name)]
    assert cli.main(argv) == 0
    assert cli.main(["eval", str(out), "--episodes", "2"]) == 0
    assert "seed 1:" in capsys.readouterr().out


ROOT = Path(__file__).resolve().parents[1]
SUBPROCESS_ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


def snapshot(folder):
    """Every file and folder under `folder`, files with their bytes and modification time."""
    return {str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns) if p.is_file() else None
            for p in sorted(Path(folder).rglob("*"))}


def assert_one_error_line(capsys, message):
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rljax: error: "), err
    assert message in lines[0]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["train", "q_learning", "--seeds", "0"], "--seeds must be a positive integer"),
        (["train", "q_learning", "--chunks", "0"], "--chunks must be a positive integer"),
        (["train", "q_learning", "--chunks", "-3"], "--chunks must be a positive integer"),
        (["train", "q_learning", "--chunks", "some"], "option --chunks expects int"),
        (["sweep", "q_learning", "--grid", "learning_rate"], "--grid expects FIELD=V1,V2,..."),
        (["sweep", "q_learning", "--grid", "learning_rate="], "--grid expects FIELD=V1,V2,..."),
        (["sweep", "q_learning", "--grid", "learning_rat=0.1,0.2"], "'learning_rat' is not a q_learning Config field"),
        (["sweep", "q_learning", "--grid", "learning_rate=fast,slow"], "--grid learning_rate values must be float"),
        (["sweep", "q_learning", "--grid"], "--grid needs FIELD=V1,V2,..."),
        (["sweep", "q_learning", "--seeds", "0", "--grid", "learning_rate=0.1"], "--seeds must be a positive integer"),
    ],
)
def test_bad_run_options_print_one_line_exit_2_and_write_nothing(argv, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # the default run folder would go to ./runs
    (tmp_path / "keep.txt").write_text("a user's file")
    before = snapshot(tmp_path)
    assert cli.main([*argv[:2], *tiny_flags("q_learning"), *argv[2:]]) == 2
    assert_one_error_line(capsys, message)
    assert snapshot(tmp_path) == before


def test_eval_of_a_corrupted_checkpoint_is_one_line_and_changes_nothing(run_folder, tmp_path, capsys):
    folder = tmp_path / "corrupted"
    shutil.copytree(run_folder, folder)
    data = bytearray((folder / "checkpoint.msgpack").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (folder / "checkpoint.msgpack").write_bytes(bytes(data))
    before = snapshot(folder)
    assert cli.main(["eval", str(folder)]) == 2
    assert_one_error_line(capsys, "corrupted")
    assert snapshot(folder) == before


def test_resume_of_a_complete_run_is_refused_and_changes_nothing(run_folder, capsys):
    assert json.loads((run_folder / "status.json").read_text())["complete"] is True
    before = snapshot(run_folder)
    assert cli.main(["resume", str(run_folder), "--no-progress"]) == 2
    assert_one_error_line(capsys, "is a complete run")
    assert snapshot(run_folder) == before


def test_sweep_on_the_command_line_writes_its_files(tmp_path, capsys):
    out = tmp_path / "sweep"
    rates = [0.1, 0.5]
    argv = ["sweep", "q_learning", "--grid", "learning_rate=0.1,0.5", "--seeds", "2", "--seed", "4",
            "--eval-episodes", "3", "--out", str(out), *tiny_flags("q_learning")]
    assert cli.main(argv) == 0
    config = tiny_config("q_learning")
    info = json.loads((out / "config.json").read_text())
    assert info["algo"] == "q_learning" and info["grid"] == {"learning_rate": rates} and info["seeds"] == 2
    summary = json.loads((out / "summary.json").read_text())
    assert [row["learning_rate"] for row in summary["summary"]] == rates
    assert all(row["num_seeds"] == 2 for row in summary["summary"])
    table = (out / "summary.md").read_text().strip().splitlines()
    assert len(table) == 2 + len(rates) and table[2].startswith("| 0.1 |") and table[3].startswith("| 0.5 |")
    with Image.open(out / "curves.png") as image:
        assert image.size[0] > 300 and image.size[1] > 200

    # the files hold what the library's sweep gives for the same arguments
    expected = sweep_lib.sweep(q_learning, jax.random.key(4), config, num_seeds=2,
                               grid={"learning_rate": rates}, num_eval_episodes=3)
    for point, rate in enumerate(rates):
        written = cli.read_metrics_csv(out / f"metrics_{point}.csv")
        assert set(written) == set(expected["metrics"])
        assert written["episode_return"].shape == (2, config.num_iterations)
        chex.assert_trees_all_equal(
            dict(written), {name: values[point].astype(float)
                            for name, values in expected["metrics"].items()})
        assert summary["summary"][point]["mean"] == expected["summary"][point]["mean"]
    assert "| 0.5 |" in capsys.readouterr().out


def test_default_chunk_count_is_about_ten_of_one_length():
    assert cli.auto_chunks(3) == 3  # short runs: a checkpoint per iteration
    assert cli.auto_chunks(10) == 10
    assert cli.auto_chunks(195) == 13  # 195 = 13 x 15 (10, 11, 12 do not divide it)
    assert cli.auto_chunks(200) == 10
    assert cli.auto_chunks(976) == 8  # 976 = 8 x 122; 9 ... 12 do not divide it
    assert cli.auto_chunks(97) == 10  # a prime: no length fits, two lengths it is
    for n in (3, 10, 195, 200, 976, 97, 4000):
        k = cli.auto_chunks(n)
        assert 1 <= k <= max(n, 1) and (n <= 10 or 5 <= k <= 20)


@pytest.mark.bitwise_across_programs
def test_sigterm_stops_after_a_checkpoint_and_resume_finishes_identically(tmp_path, monkeypatch, capsys):
    status, whole = train(tmp_path, "--chunks", "1", name="whole", algo="q_learning")
    assert status == 0
    real_save = checkpoint.save
    saves = []

    def save_then_terminate(*args, **kwargs):
        real_save(*args, **kwargs)
        saves.append(kwargs["extra"]["iterations"])
        if len(saves) == 1:
            os.kill(os.getpid(), signal.SIGTERM)  # handled: the run stops after this checkpoint

    monkeypatch.setattr(checkpoint, "save", save_then_terminate)
    status, cut = train(tmp_path, name="cut", algo="q_learning")  # default chunks: 3 of 1 iteration
    # checkpoints are written beside the next chunk, so the signal lands after chunk 1 or 2
    assert status == 128 + signal.SIGTERM and saves in ([1], [1, 2])
    done = saves[-1]
    assert f"interrupted (SIGTERM) after {done} of 3 iterations" in capsys.readouterr().err
    status_file = json.loads((cut / "status.json").read_text())
    assert status_file["complete"] is False and status_file["iterations_done"] == done
    assert int(checkpoint.load(cut / "checkpoint.msgpack").extra["iterations"]) == done
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler is gone again
    monkeypatch.setattr(checkpoint, "save", real_save)
    assert cli.main(["resume", str(cut), "--no-progress"]) == 0
    assert (cut / "metrics.csv").read_bytes() == (whole / "metrics.csv").read_bytes()


def test_the_commands_that_run_several_programs_or_members_get_every_core():
    assert cli._runs_several_members(["sweep", "ppo"])
    assert cli._runs_several_members(["reproduce", "--quick"])  # grids side by side
    assert cli._runs_several_members(["train", "ppo", "--seeds", "4"])
    assert cli._runs_several_members(["train", "ppo", "--seeds=2"])
    assert not cli._runs_several_members(["train", "ppo"])
    assert not cli._runs_several_members(["train", "ppo", "--seeds", "1"])
    assert not cli._runs_several_members(["eval", "run"])
    assert not cli._runs_several_members(["render", "run"])


def test_seed_devices_divide_the_seeds():
    """With 4 devices (a fresh process: this one has 1), S seeds go over the most devices whose
    count divides S: 1 -> 1, 2 -> 2, 3 -> 3, 4 -> 4, 6 -> 3, 8 -> 4, 5 -> 1."""
    code = ("import json, jax; from rljax.runtime import engine; "
            "print(json.dumps({n: [d.id for d in engine.seed_devices(n)] for n in (1, 2, 3, 4, 5, 6, 8)}))")
    env = {**SUBPROCESS_ENV, "XLA_FLAGS": "--xla_force_host_platform_device_count=4"}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                          timeout=120, check=True)
    used = json.loads(done.stdout.strip().splitlines()[-1])
    assert used == {"1": [0], "2": [0, 1], "3": [0, 1, 2], "4": [0, 1, 2, 3], "5": [0],
                    "6": [0, 1, 2], "8": [0, 1, 2, 3]}