"""The `rljax` command line on a Box action space: train, eval, render and plot PPO on
Pendulum-v1 with a tiny config, and the one-line refusal of algorithms that cannot act there."""

import json
import math
import shutil

import gymnasium
import jax
import numpy as np
import pytest
from gymnax.environments import spaces
from PIL import Image, ImageSequence

from rljax import cli
from rljax.runtime import checkpoint
from rljax.tools import render

pytestmark = [pytest.mark.timeout(300), pytest.mark.xdist_group("cli_continuous")]  # one worker runs its module fixtures

# Tiny PPO: 2 envs x 100 steps x 3 iterations, so each env's first episode (Pendulum: always
# 200 steps, Gymnasium's TimeLimit) ends in the second iteration.
TINY_PPO = ["--num-envs", "2", "--num-steps", "100", "--total-timesteps", "600",
            "--num-minibatches", "2", "--update-epochs", "1",
            "--actor-hidden", "8", "--critic-hidden", "8"]
EPISODE_STEPS = 200  # gymnasium.make("Pendulum-v1").spec.max_episode_steps
# Gymnasium's Pendulum cost per step is theta^2 + 0.1 thetadot^2 + 0.001 u^2 with |theta| <= pi,
# |thetadot| <= 8, |u| <= 2, so an episode's return lies in [-200 * that maximum, 0].
WORST_RETURN = -EPISODE_STEPS * (math.pi ** 2 + 0.1 * 8 ** 2 + 0.001 * 2 ** 2)


@pytest.fixture(scope="module")
def pendulum_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli_continuous") / "ppo-pendulum"
    status = cli.main(["train", "ppo", "--env", "Pendulum-v1", "--seeds", "2", "--no-progress",
                       "--eval-episodes", "2", "--out", str(out), *TINY_PPO])
    assert status == 0
    return out


def test_train_ppo_on_pendulum_learns_a_gaussian_policy(pendulum_run):
    summary = json.loads((pendulum_run / "summary.json").read_text())
    assert summary["env_id"] == "Pendulum-v1" and summary["seeds"] == 2
    per_seed = np.asarray(summary["eval_return_per_seed"])
    assert per_seed.shape == (2,)
    assert np.all((WORST_RETURN <= per_seed) & (per_seed <= 0.0)), per_seed
    assert summary["env_steps_total"] == 2 * 600
    metrics = cli.read_metrics_csv(pendulum_run / "metrics.csv")
    # A 1-D Gaussian with log-std initialised to 0 has entropy (1 + log(2 pi)) / 2 = 1.4189...;
    # a categorical over Box(1,)'s "one action" (the bug this guards) would have entropy 0.
    np.testing.assert_allclose(metrics["entropy"][:, 0], 0.5 * (1 + math.log(2 * math.pi)), atol=5e-3)
    # no episode ends in the first iteration (100 of 200 steps), each env's first in the second
    np.testing.assert_array_equal(metrics["episodes_completed"], [[0, 2, 0], [0, 2, 0]])


def test_eval_prints_a_pendulum_return_per_seed(pendulum_run, capsys):
    assert cli.main(["eval", str(pendulum_run), "--episodes", "2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines[:2]] == ["seed 0", "seed 1"]
    for line in lines[:2]:
        value = float(line.split("mean return ")[1].split()[0])
        assert WORST_RETURN <= value <= 0.0, line
    assert lines[2].startswith("ppo Pendulum-v1: mean ")


def test_render_draws_a_whole_pendulum_episode(pendulum_run, tmp_path, capsys):
    gif = tmp_path / "pendulum.gif"
    assert cli.main(["render", str(pendulum_run), "--out", str(gif), "--seed-index", "1"]) == 0
    assert capsys.readouterr().out.startswith(f"{gif}: {EPISODE_STEPS + 1} frames")
    with Image.open(gif) as image:
        assert image.size == (500, 500)  # Gymnasium's Pendulum screen_dim
        frames, delays = [], []
        for frame in ImageSequence.Iterator(image):
            frames.append(np.asarray(frame.convert("RGB")))
            delays.append(frame.info["duration"])
    # Gymnasium's 30 fps as a GIF delay in whole hundredths of a second
    delay = 10 * round(100 / gymnasium.make("Pendulum-v1").unwrapped.metadata["render_fps"])
    # The reset state and one frame per step: 201 frames of `delay` each. Pillow stores a run of
    # identical frames (a swing's turning point, sub-pixel apart) as one frame shown that many
    # times longer, so the GIF's frames may be fewer, but their delays add up to 201 frames.
    assert sum(delays) == (EPISODE_STEPS + 1) * delay
    assert all(d % delay == 0 for d in delays) and len(frames) <= EPISODE_STEPS + 1
    assert len(frames) > EPISODE_STEPS // 2 and not np.array_equal(frames[0], frames[-1])
    assert cli.main(["render", str(pendulum_run), "--out", str(gif)]) == 2  # no silent overwrite


def _dark_extent(frame: np.ndarray) -> float:
    """Largest distance in pixels of a dark pixel from the pendulum's pivot: the pivot dot alone
    (radius 0.05 * scale = 5 px) or, when a torque u was applied, Gymnasium's torque arrow,
    whose radius is scale * |u| / 4 with scale = 500 / 4.4 px per metre."""
    rows, cols = np.nonzero(frame.max(axis=-1) < 80)
    return float(np.hypot(rows - 249, cols - 250).max())  # the pivot: pixel (250, 249)


def test_render_steps_the_env_with_the_policys_greedy_mean(pendulum_run, tmp_path):
    # The same run with an actor whose mean is 1.0 N m in every state (zero last-layer kernel,
    # bias 1): a greedy render must apply u = 1 at every step, so every frame after the reset
    # shows an arrow of radius scale / 4 = 28.4 px. (A sampled action, std 1, would vary it; an
    # integer action of a one-action Discrete space would be u = 0 and draw none.)
    run = tmp_path / "constant-torque"
    shutil.copytree(pendulum_run, run)
    ckpt = checkpoint.load(run / "checkpoint.msgpack")
    actor = dict(ckpt.state.params["params"]["actor"])
    last = max(actor, key=lambda name: int(name.split("_")[1]))
    actor[last] = {"kernel": np.zeros_like(actor[last]["kernel"]),
                   "bias": np.ones_like(actor[last]["bias"])}
    params = {"params": {**ckpt.state.params["params"], "actor": actor}}
    state = ckpt.state.replace(params=params) if hasattr(ckpt.state, "replace") else \
        ckpt.state._replace(params=params)
    checkpoint.save(run / "checkpoint.msgpack", ckpt.algo, ckpt.config, state, ckpt.metrics,
                    num_seeds=ckpt.num_seeds, extra=ckpt.extra, overwrite=True)
    gif = tmp_path / "constant-torque.gif"
    assert cli.main(["render", str(run), "--out", str(gif)]) == 0
    with Image.open(gif) as image:
        extents = [_dark_extent(np.asarray(f.convert("RGB"))) for f in ImageSequence.Iterator(image)]
    radius = 500 / 4.4 / 4
    assert extents[0] < 8  # the reset state: no torque applied yet
    head = 0.35 * radius / 2  # the arrowhead's half width beyond the arc
    assert all(radius - 1 <= e <= radius + head + 2 for e in extents[1:]), extents


def test_plot_shows_pendulum_curves_from_the_first_finished_episode(pendulum_run, tmp_path):
    png = tmp_path / "curves.png"
    assert cli.main(["plot", str(pendulum_run), "--out", str(png)]) == 0
    with Image.open(png) as image:
        assert image.size == (700, 450)
        pixels = np.asarray(image.convert("RGB")).astype(int)
    assert (np.abs(pixels - (31, 119, 180)).max(axis=-1) <= 10).sum() > 20  # the tab:blue line


def test_learning_curve_starts_when_every_seed_has_finished_an_episode():
    # Seed 1's first episode ends in iteration 2; until then its return is the placeholder 0.
    metrics = {
        "env_steps": np.array([[100, 200, 300, 400], [100, 200, 300, 400]]),
        "episode_return": np.array([[0.0, -900.0, -800.0, -600.0], [0.0, 0.0, -700.0, -500.0]]),
        "episode_length": np.array([[0.0, 200.0, 200.0, 200.0], [0.0, 0.0, 200.0, 200.0]]),
        "diverged": np.array([[0, 0, 0, 1], [0, 0, 0, 0]]),
    }
    env_steps, returns = cli.learning_curve(metrics)
    np.testing.assert_array_equal(env_steps, [[300, 400], [300, 400]])
    np.testing.assert_array_equal(returns, [[-800.0, np.nan], [-700.0, -500.0]])
    unfinished = {**metrics, "episode_length": np.zeros((2, 4))}
    assert cli.learning_curve(unfinished)[1].shape == (2, 0)


def test_plot_refuses_a_run_in_which_no_episode_ended(pendulum_run, tmp_path, capsys):
    run = tmp_path / "unfinished"
    run.mkdir()
    (run / "config.json").write_text((pendulum_run / "config.json").read_text())
    rows = (pendulum_run / "metrics.csv").read_text().splitlines()
    (run / "metrics.csv").write_text("\n".join(rows[:1] + [r for r in rows[1:] if r.split(",")[1] == "0"]))
    png = tmp_path / "curves.png"
    assert cli.main(["plot", str(run), "--out", str(png)]) == 2
    err = capsys.readouterr().err
    assert "no episode ended" in err and len(err.strip().splitlines()) == 1 and not png.exists()


@pytest.mark.parametrize("env_id", sorted(render.renderable_ids()))
def test_default_fps_is_gymnasiums(env_id):
    assert render.default_fps(env_id) == gymnasium.make(env_id).unwrapped.metadata["render_fps"]


def test_random_act_samples_a_box_within_its_bounds():
    act = render.random_act(spaces.Box(-1.0, 1.0, (1,)))
    actions = np.asarray(act(None, np.zeros((256, 2)), jax.random.key(0)))
    assert actions.shape == (256, 1) and actions.dtype == np.float32
    assert actions.min() >= -1.0 and actions.max() <= 1.0 and actions.std() > 0.4  # U(-1, 1): 0.577
    frames = render.rollout_frames(jax.random.key(1), "MountainCarContinuous-v0", act, None, num_steps=3)
    assert frames.shape == (4, 400, 600, 3)


@pytest.mark.parametrize("algo", ["dqn", "q_learning"])
def test_train_refuses_a_box_action_space_in_one_line(algo, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # the default run folder would be runs/... here
    status = cli.main(["train", algo, "--env", "Pendulum-v1", "--no-progress"])
    err = capsys.readouterr().err
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rljax: error:"), err
    assert "Pendulum-v1" in lines[0] and "Box(low=-2, high=2, shape=(1,))" in lines[0]
    assert "PPO, REINFORCE" in lines[0]
    assert list(tmp_path.iterdir()) == []
