"""The `rljax` command line end to end with tiny configs in a temporary folder."""

import json

import jax
import numpy as np
import pytest
from PIL import Image

from rljax import checkpoint, cli
from rljax.algos import ppo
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
    for name in ("config.json", "metrics.csv", "checkpoint.msgpack", "summary.json"):
        assert (run_folder / name).is_file(), name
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
        (["train", "sac"], "unknown algorithm 'sac'"),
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


def test_progress_bar_leaves_results_unchanged():
    config = tiny_config("ppo")
    keys = jax.random.split(jax.random.key(0), 2)
    bar = cli.ProgressBar(config.num_iterations * config.steps_per_iteration, 2, refresh_s=0.0)
    seen = []
    record = lambda metrics: (seen.append(metrics), bar(metrics))  # noqa: E731
    _, with_bar, _, _ = cli.train_seeds(ppo, config, keys, progress=record)
    bar.close()
    _, without, _, _ = cli.train_seeds(ppo, config, keys)
    assert bar.max_steps == config.num_iterations * config.steps_per_iteration
    assert len(seen) == 2 * config.num_iterations
    for name in without:
        np.testing.assert_array_equal(np.asarray(with_bar[name]), np.asarray(without[name]), err_msg=name)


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


@pytest.mark.parametrize("algo_name", ["reinforce", "dqn", "q_learning"])
def test_every_algorithm_trains_and_evaluates_from_the_command_line(algo_name, tmp_path, capsys):
    out = tmp_path / algo_name
    argv = ["train", algo_name, "--seeds", "2", "--no-progress", "--eval-episodes", "2",
            "--out", str(out), *tiny_flags(algo_name)]
    assert cli.main(argv) == 0
    assert cli.main(["eval", str(out), "--episodes", "2"]) == 0
    assert "seed 1:" in capsys.readouterr().out
