"""Frames are drawn where Gymnasium's renderers draw them, episodes roll out in one scan, GIFs
round-trip through Pillow, and nothing needs a display or pygame."""

from __future__ import annotations

import math
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from PIL import Image

import rljax
from rljax.tools import render
from rljax.envs.acrobot import EnvState as AcrobotState
from rljax.envs.cartpole import EnvState as CartPoleState


def cartpole_state(x=0.0, theta=0.0):
    return CartPoleState(x=x, x_dot=0.0, theta=theta, theta_dot=0.0, time=0)


def acrobot_state(theta_1=0.0, theta_2=0.0):
    return AcrobotState(
        joint_angle1=theta_1, joint_angle2=theta_2, velocity_1=0.0, velocity_2=0.0, time=0
    )


def mask_of(frame, colour, tolerance=40):
    return (np.abs(frame.astype(int) - np.array(colour)).max(axis=-1) <= tolerance)


def pixel(frame, x, y):
    """The pixel at Gymnasium's drawing coordinates (x right, y up from the bottom)."""
    return frame[frame.shape[0] - 1 - int(round(y)), int(round(x))]


def test_frames_are_uint8_rgb_in_gymnasium_sizes():
    cartpole = render.render_frame("CartPole-v1", cartpole_state())
    acrobot = render.render_frame("Acrobot-v1", acrobot_state())
    assert cartpole.shape == (400, 600, 3) and cartpole.dtype == np.uint8
    assert acrobot.shape == (500, 500, 3) and acrobot.dtype == np.uint8


def test_the_pole_leans_the_way_theta_says():
    def pole_centre_x(theta):
        frame = render.render_frame("CartPole-v1", cartpole_state(theta=theta))
        return np.nonzero(mask_of(frame, render.CART_POLE))[1].mean()

    upright, right, left = pole_centre_x(0.0), pole_centre_x(0.3), pole_centre_x(-0.3)
    assert upright == pytest.approx(300.0, abs=1.0)
    assert right > upright + 10 and left < upright - 10  # sin(0.3) * 60 px = 18 px
    assert right - upright == pytest.approx(upright - left, abs=1.0)


def test_cart_pole_and_track_sit_where_gymnasium_draws_them():
    params = rljax.make("CartPole-v1")[1]
    x, theta = 1.0, 0.25
    frame = render.render_frame("CartPole-v1", cartpole_state(x=x, theta=theta), supersample=1)
    scale = 600 / (2 * params.x_threshold)  # 125 px per metre
    cart_x, axle_y = x * scale + 300, 100 + 30 / 4
    reach = scale * 2 * params.length - 5 - 3  # 3 px inside the pole's far end
    tip = (cart_x + reach * math.sin(theta), axle_y + reach * math.cos(theta))
    assert (pixel(frame, *tip) == render.CART_POLE).all()
    assert (pixel(frame, cart_x - 20, 100 - 10) == render.BLACK).all()  # the cart's body
    assert (pixel(frame, 5, 100) == render.BLACK).all()  # the track
    assert (pixel(frame, cart_x, axle_y) == render.CART_AXLE).all()
    assert (pixel(frame, 5, 300) == render.WHITE).all()


def test_acrobot_links_hang_down_at_zero_and_reach_the_goal_line_when_up():
    scale = 500 / 4.4
    down = render.render_frame("Acrobot-v1", acrobot_state(), supersample=1)
    up = render.render_frame("Acrobot-v1", acrobot_state(theta_1=math.pi), supersample=1)
    rows_down = np.nonzero(mask_of(down, render.ACROBOT_LINK))[0]
    rows_up = np.nonzero(mask_of(up, render.ACROBOT_LINK))[0]
    assert rows_down.min() >= 250 - 0.1 * scale - 1  # nothing above the pivot but the width
    assert rows_up.max() <= 250 + 0.1 * scale + 1
    # The free end: two link lengths below the pivot, and the goal line one length above it.
    assert (pixel(down, 250, 250 - 1.9 * scale) == render.ACROBOT_LINK).all()
    assert (pixel(down, 10, 250 + scale) == render.BLACK).all()
    assert (pixel(down, 250, 250) == render.ACROBOT_JOINT).all()
    assert (pixel(down, 250, 250 - scale) == render.ACROBOT_JOINT).all()  # the elbow


def test_acrobot_second_link_angle_is_relative_to_the_first():
    scale = 500 / 4.4
    # First link hanging down, second bent a quarter turn counter-clockwise: it points right.
    frame = render.render_frame("Acrobot-v1", acrobot_state(theta_2=math.pi / 2), supersample=1)
    assert (pixel(frame, 250 + 0.9 * scale, 250 - scale) == render.ACROBOT_LINK).all()


def test_unknown_environment_is_refused_by_name():
    with pytest.raises(ValueError, match="Breakout-MinAtar.*CartPole-v1"):
        render.render_frame("Breakout-MinAtar", None)


@pytest.mark.timeout(120)
def test_rollout_frames_show_one_episode_from_reset_to_its_end():
    env_id = "CartPole-v1"
    env, params = rljax.make(env_id)
    act = render.random_act(env.num_actions)
    key = jax.random.key(3)
    states, length, episode_return = render.rollout_states(key, env_id, act, None, 60, params)
    length = int(length)
    assert 8 <= length < 60  # a random policy drops the pole within 60 steps, never under 8
    assert float(episode_return) == length  # +1 per step
    final = jax.tree.map(lambda leaf: leaf[length], states)
    assert bool(env.is_terminated(final, params))
    # After the end the state is held, never auto-reset.
    np.testing.assert_array_equal(states.theta[length:], states.theta[length])
    assert int(states.time[0]) == 0

    frames = render.rollout_frames(key, env_id, act, None, num_steps=60, supersample=1)
    assert frames.shape == (length + 1, 400, 600, 3) and frames.dtype == np.uint8
    np.testing.assert_array_equal(
        frames[-1], render.render_frame(env_id, final, params, supersample=1)
    )


def test_gif_round_trips_through_pillow(tmp_path):
    frames = np.stack(
        [
            render.render_frame("CartPole-v1", cartpole_state(theta=t), supersample=1)
            for t in (-0.2, -0.1, 0.0, 0.1, 0.2)
        ]
    )
    out = render.save_gif(frames, tmp_path / "gifs" / "cartpole.gif", fps=50)
    with Image.open(out) as gif:
        assert gif.n_frames == 5
        assert gif.size == (600, 400)
        assert gif.info["duration"] == 20
        gif.seek(4)
        last = np.asarray(gif.convert("RGB"))
    # Few colours, one palette: the frame comes back almost exactly.
    assert np.abs(last.astype(int) - frames[4].astype(int)).max() <= 8


def test_save_gif_rejects_frames_that_are_not_uint8_rgb(tmp_path):
    with pytest.raises(ValueError, match="uint8"):
        render.save_gif(np.zeros((2, 4, 4, 3), np.float32), tmp_path / "x.gif")


def test_frames_match_gymnasium_rgb_array_rendering_when_pygame_is_installed():
    pytest.importorskip("pygame")
    gymnasium = pytest.importorskip("gymnasium")
    env = gymnasium.make("CartPole-v1", render_mode="rgb_array")
    env.reset(seed=0)
    env.unwrapped.state = np.array([0.5, 0.0, 0.15, 0.0])
    theirs = env.render()
    ours = render.render_frame("CartPole-v1", cartpole_state(x=0.5, theta=0.15))
    env.close()
    differing = (np.abs(theirs.astype(int) - ours.astype(int)).max(axis=-1) > 96).mean()
    assert differing < 0.005


def test_drawing_never_imports_pygame():
    """In a fresh process (other tests import pygame for Gymnasium's pictures)."""
    import os
    import subprocess
    from pathlib import Path

    code = (
        "import sys, jax\n"
        "from rljax import render\n"
        "import rljax\n"
        "for env_id in ('CartPole-v1', 'Acrobot-v1', 'Pendulum-v1', 'MountainCar-v0', "
        "'MountainCarContinuous-v0'):\n"
        "    env, params = rljax.make(env_id)\n"
        "    _, state = env.reset(jax.random.key(0), params)\n"
        "    assert render.render_frame(env_id, state).ndim == 3\n"
        "assert 'pygame' not in sys.modules, 'rljax.tools.render imported pygame'\n"
    )
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(root)})
    assert done.returncode == 0, done.stderr[-2000:]
