"""Pendulum and MountainCar frames are drawn where Gymnasium's renderers draw them (by hand from
Gymnasium's geometry, and against Gymnasium's own pictures when pygame is installed)."""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest

import rljax
from rljax.tools import render
from rljax.envs.continuous_mountain_car import EnvState as ContinuousCarState
from rljax.envs.mountain_car import EnvState as CarState
from rljax.envs.pendulum import EnvState as PendulumState

PENDULUM_SCALE = 500 / 4.4  # Gymnasium: the view spans +-2.2 m


def pendulum_state(theta=0.0, last_u=0.0):
    return PendulumState(theta=theta, theta_dot=0.0, last_u=last_u, time=0)


def mask_of(frame, colour, tolerance=40):
    return np.abs(frame.astype(int) - np.array(colour)).max(axis=-1) <= tolerance


def pixel(frame, x, y):
    """The pixel at Gymnasium's drawing coordinates (x right, y up from the bottom)."""
    return frame[frame.shape[0] - 1 - int(round(y)), int(round(x))]


def test_frames_are_uint8_rgb_in_gymnasium_sizes():
    assert render.render_frame("Pendulum-v1", pendulum_state()).shape == (500, 500, 3)
    for env_id, cls in [("MountainCar-v0", CarState), ("MountainCarContinuous-v0", ContinuousCarState)]:
        frame = render.render_frame(env_id, cls(position=-0.5, velocity=0.0, time=0))
        assert frame.shape == (400, 600, 3) and frame.dtype == np.uint8
    assert {"Pendulum-v1", "MountainCar-v0", "MountainCarContinuous-v0"} <= set(render.renderable_ids())


@pytest.mark.parametrize("theta", [0.0, math.pi / 2, 2.5, -1.0])
def test_pendulum_rod_points_up_at_zero_and_turns_counter_clockwise(theta):
    frame = render.render_frame("Pendulum-v1", pendulum_state(theta=theta), supersample=1)
    # Gymnasium rotates the rod (pointing right) by theta + pi/2: theta = 0 is straight up.
    reach = 0.8 * PENDULUM_SCALE
    tip = (250 + reach * -math.sin(theta), 250 + reach * math.cos(theta))
    assert (pixel(frame, *tip) == render.PENDULUM_ROD).all()
    opposite = (250 + reach * math.sin(theta), 250 - reach * math.cos(theta))
    assert (pixel(frame, *opposite) == render.WHITE).all()
    assert (pixel(frame, 250, 250) == render.BLACK).all()  # the pivot
    # the rod's round end at 1 m, 0.1 m wide
    end = (250 - PENDULUM_SCALE * math.sin(theta), 250 + PENDULUM_SCALE * math.cos(theta))
    assert (pixel(frame, *end) == render.PENDULUM_ROD).all()
    rod_pixels = mask_of(frame, render.PENDULUM_ROD).sum()
    # area: a 1 m x 0.2 m bar plus two half discs of radius 0.1 m (less the pivot's dot)
    expected = PENDULUM_SCALE**2 * (0.2 + math.pi * 0.01)
    assert rod_pixels == pytest.approx(expected, rel=0.05)


def black_pixels(frame):
    """(rows, columns) of the black pixels other than the pivot's dot."""
    black = mask_of(frame, render.BLACK, tolerance=60)
    black[240:261, 240:261] = False
    return np.nonzero(black)


def upper_half_side(mask_rows, mask_columns, height, width):
    """+1 when the upper half's black pixels lie mostly right of the centre, -1 when left."""
    upper = mask_rows < height / 2
    right = np.sum(mask_columns[upper] > width / 2)
    left = np.sum(mask_columns[upper] < width / 2)
    assert max(left, right) > 3 * min(left, right), (left, right)
    return 1 if right > left else -1


def test_pendulum_torque_arrow_grows_with_the_torque_and_turns_with_its_sign():
    frame = lambda u: render.render_frame("Pendulum-v1", pendulum_state(last_u=u))  # noqa: E731
    assert len(black_pixels(frame(0.0))[0]) == 0
    _, small = black_pixels(frame(0.5))
    _, large = black_pixels(frame(2.0))
    # Gymnasium scales its arrow picture to scale * |u| / 2 pixels across
    assert np.ptp(large) == pytest.approx(PENDULUM_SCALE * 2.0 / 2, rel=0.15)
    assert np.ptp(small) == pytest.approx(PENDULUM_SCALE * 0.5 / 2, rel=0.2)
    # the sign mirrors the arrow left to right
    assert upper_half_side(*black_pixels(frame(2.0)), 500, 500) == -upper_half_side(
        *black_pixels(frame(-2.0)), 500, 500
    )


def test_pendulum_torque_arrows_turn_as_gymnasiums_picture():
    from pathlib import Path

    from PIL import Image

    gymnasium = pytest.importorskip("gymnasium")
    asset = Path(gymnasium.__file__).parent / "envs/classic_control/assets/clockwise.png"
    alpha = np.asarray(Image.open(asset).convert("RGBA"))[..., 3] > 128
    # Gymnasium draws the picture as it is for negative torque, mirrored for positive
    clockwise = upper_half_side(*np.nonzero(alpha), *alpha.shape)
    for torque, expected in [(-2.0, clockwise), (1.0, -clockwise)]:
        frame = render.render_frame("Pendulum-v1", pendulum_state(last_u=torque))
        assert upper_half_side(*black_pixels(frame), 500, 500) == expected, torque


def car_geometry(params, position):
    """Gymnasium's: scale, the car's ground point and tilt (cos(3 x) radians)."""
    scale = 600 / (params.max_position - params.min_position)
    height = math.sin(3 * position) * 0.45 + 0.55
    return scale, (position - params.min_position) * scale, 10 + height * scale, math.cos(3 * position)


@pytest.mark.parametrize("env_id, cls", [("MountainCar-v0", CarState), ("MountainCarContinuous-v0", ContinuousCarState)])
@pytest.mark.parametrize("position", [-0.5, -1.1, 0.3])
def test_car_wheels_hill_and_flag_sit_where_gymnasium_draws_them(env_id, cls, position):
    params = rljax.make(env_id)[1]
    frame = render.render_frame(env_id, cls(position=position, velocity=0.0, time=0), supersample=1)
    scale, x, y, tilt = car_geometry(params, position)
    # the car's body: 40 x 20 px, bottom centre on the ground point, rotated by the tilt
    centre = (x - 10 * math.sin(tilt), y + 10 * math.cos(tilt))
    assert (pixel(frame, *centre) == render.BLACK).all()
    for offset in (10.0, -10.0):  # wheels at +-carwidth / 4
        assert (pixel(frame, x + offset * math.cos(tilt), y + offset * math.sin(tilt)) == render.CAR_WHEEL).all()
    # the flag: a 25 px yellow pennant 40-50 px above the hill at the goal
    flag_x = int((params.goal_position - params.min_position) * scale)
    flag_y = int((math.sin(3 * params.goal_position) * 0.45 + 0.55) * scale) + 50
    assert (pixel(frame, flag_x + 8, flag_y - 5) == render.GOAL_FLAG).all()
    assert (pixel(frame, flag_x, flag_y - 30) == render.BLACK).all()  # the flag pole
    # the hill: a black line through (x, height(x)) across the whole width
    for hill_x in (-1.0, -0.2, 0.5):
        column = int(round((hill_x - params.min_position) * scale))
        row = 399 - (math.sin(3 * hill_x) * 0.45 + 0.55) * scale
        rows = np.nonzero(mask_of(frame[:, column], render.BLACK, tolerance=100))[0]
        assert np.min(np.abs(rows - row)) <= 1.5, hill_x
    assert (pixel(frame, 300, 390) == render.WHITE).all()


def test_rollout_frames_draw_a_pendulum_episode_to_its_time_limit():
    env, params = rljax.make("Pendulum-v1")

    def act(policy_params, obs, key):
        return jax.random.uniform(key, (obs.shape[0], 1), minval=-2.0, maxval=2.0)

    frames = render.rollout_frames(jax.random.key(0), "Pendulum-v1", act, None, num_steps=20, supersample=1)
    assert frames.shape == (21, 500, 500, 3)
    assert not np.array_equal(frames[0], frames[-1])


@pytest.mark.parametrize("env_id, state", [
    ("Pendulum-v1", {"theta": 0.5, "last_u": -1.5}),
    ("Pendulum-v1", {"theta": 2.0, "last_u": 1.0}),
    ("MountainCar-v0", {"position": -1.1}),
    ("MountainCarContinuous-v0", {"position": 0.3}),
])
def test_frames_match_gymnasium_rgb_array_rendering_when_pygame_is_installed(env_id, state, monkeypatch):
    pytest.importorskip("pygame")
    gymnasium = pytest.importorskip("gymnasium")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    reference = gymnasium.make(env_id, render_mode="rgb_array")
    reference.reset(seed=0)
    if env_id == "Pendulum-v1":
        reference.unwrapped.state = np.array([state["theta"], 0.0])
        reference.unwrapped.last_u = state["last_u"]
        ours = render.render_frame(env_id, pendulum_state(**state))
    else:
        reference.unwrapped.state = np.array([state["position"], 0.0])
        cls = CarState if env_id == "MountainCar-v0" else ContinuousCarState
        ours = render.render_frame(env_id, cls(position=state["position"], velocity=0.0, time=0))
    theirs = reference.render()
    reference.close()
    differing = (np.abs(theirs.astype(int) - ours.astype(int)).max(axis=-1) > 96).mean()
    assert differing < 0.005
