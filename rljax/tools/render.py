"""Frames of CartPole, Acrobot, Pendulum and MountainCar (both) drawn with Pillow from environment states (no display, no
pygame), in the geometry and colours of Gymnasium's renderers, and GIFs of whole episodes.

The episode itself runs as one `lax.scan`; only the drawing happens on the host.
"""

from __future__ import annotations

import math
import os
from functools import partial
from pathlib import Path
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from PIL import Image, ImageDraw

from rljax.runtime.atomic import atomic_write

# act(params, obs [N, *obs_shape], key) -> action int32[N] (Discrete) or float[N, d] (Box),
# as in rljax.core.evaluate
Act = Callable[[Any, jax.Array, jax.Array], jax.Array]

WHITE = (255, 255, 255)
BLACK = (0, 0, 0)
# Gymnasium's classic_control colours.
CART_POLE = (202, 152, 101)
CART_AXLE = (129, 132, 203)
ACROBOT_LINK = (0, 204, 204)
ACROBOT_JOINT = (204, 204, 0)
PENDULUM_ROD = (204, 77, 77)
CAR_WHEEL = (128, 128, 128)
GOAL_FLAG = (204, 204, 0)

CARTPOLE_SIZE = (600, 400)  # width, height in pixels
ACROBOT_SIZE = (500, 500)
PENDULUM_SIZE = (500, 500)
MOUNTAIN_CAR_SIZE = (600, 400)


class _Canvas:
    """A white image addressed in Gymnasium's drawing coordinates: pixels, y up from the bottom.

    Everything is drawn `supersample` times larger and box-filtered down, which stands in for
    the anti-aliased outlines pygame's gfxdraw adds.
    """

    def __init__(self, size: tuple[int, int], supersample: int) -> None:
        self.size = size
        self.scale = supersample
        self.image = Image.new("RGB", (size[0] * supersample, size[1] * supersample), WHITE)
        self.draw = ImageDraw.Draw(self.image)

    def _point(self, x: float, y: float) -> tuple[float, float]:
        # Pygame draws point (x, y) into pixel (x, y) and Gymnasium then flips the rows, so y
        # lands in row H - 1 - y; at `scale`, pixel p is the block centred on
        # p * scale + (scale - 1) / 2.
        centre = (self.scale - 1) / 2.0
        return (x * self.scale + centre, (self.size[1] - 1 - y) * self.scale + centre)

    def polygon(self, points: Sequence[tuple[float, float]], colour: tuple[int, int, int]) -> None:
        self.draw.polygon([self._point(x, y) for x, y in points], fill=colour)

    def circle(self, x: float, y: float, radius: float, colour: tuple[int, int, int]) -> None:
        cx, cy = self._point(x, y)
        r = radius * self.scale
        self.draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill=colour)

    def line(self, start: tuple[float, float], end: tuple[float, float], colour) -> None:
        self.draw.line([self._point(*start), self._point(*end)], fill=colour, width=self.scale)

    def polyline(self, points: Sequence[tuple[float, float]], colour, width: float = 1.0) -> None:
        self.draw.line(
            [self._point(x, y) for x, y in points], fill=colour,
            width=max(1, int(round(width * self.scale))), joint="curve",
        )

    def pixels(self) -> np.ndarray:
        image = self.image
        if self.scale != 1:
            image = image.reduce(self.scale)  # a box filter over scale x scale blocks
        return np.asarray(image, dtype=np.uint8).copy()


def _rotated_box(
    left: float, right: float, bottom: float, top: float, angle: float, x: float, y: float
) -> list[tuple[float, float]]:
    """Corners of an axis-aligned box rotated counter-clockwise by `angle`, then moved to (x, y)."""
    c, s = math.cos(angle), math.sin(angle)
    corners = [(left, bottom), (left, top), (right, top), (right, bottom)]
    return [(x + u * c - v * s, y + u * s + v * c) for u, v in corners]


def _cartpole_frame(state: Any, params: Any, supersample: int) -> np.ndarray:
    width = CARTPOLE_SIZE[0]
    scale = width / (2.0 * float(params.x_threshold))
    pole_width, pole_length = 10.0, scale * 2.0 * float(params.length)
    cart_width, cart_height = 50.0, 30.0
    cart_x = float(state.x) * scale + width / 2.0
    track_y = 100.0  # Gymnasium's "carty": the track's height, through the cart's middle
    axle_y = track_y + cart_height / 4.0
    canvas = _Canvas(CARTPOLE_SIZE, supersample)
    half_w, half_h = cart_width / 2, cart_height / 2
    canvas.polygon(_rotated_box(-half_w, half_w, -half_h, half_h, 0.0, cart_x, track_y), BLACK)
    # Positive theta tilts the pole clockwise (to the right), as Gymnasium rotates by -theta.
    canvas.polygon(
        _rotated_box(
            -pole_width / 2, pole_width / 2, -pole_width / 2, pole_length - pole_width / 2,
            -float(state.theta), cart_x, axle_y,
        ),
        CART_POLE,
    )
    canvas.circle(int(cart_x), int(axle_y), int(pole_width / 2), CART_AXLE)
    canvas.line((0.0, track_y), (float(width), track_y), BLACK)
    return canvas.pixels()


def _acrobot_frame(state: Any, params: Any, supersample: int) -> np.ndarray:
    size = ACROBOT_SIZE[0]
    length_1, length_2 = float(params.link_length_1), float(params.link_length_2)
    bound = length_1 + length_2 + 0.2
    scale = size / (2.0 * bound)
    offset = size / 2.0
    theta_1, theta_2 = float(state.joint_angle1), float(state.joint_angle2)
    canvas = _Canvas(ACROBOT_SIZE, supersample)
    # The goal: the free end above one link length over the pivot.
    goal_y = scale + offset
    canvas.line((-bound * scale + offset, goal_y), (bound * scale + offset, goal_y), BLACK)
    # theta_1 = 0 hangs straight down; angles are counter-clockwise.
    elbow = (
        offset + length_1 * math.sin(theta_1) * scale,
        offset - length_1 * math.cos(theta_1) * scale,
    )
    links = [
        ((offset, offset), theta_1 - math.pi / 2, length_1 * scale),
        (elbow, theta_1 + theta_2 - math.pi / 2, length_2 * scale),
    ]
    half_width = 0.1 * scale
    for (x, y), angle, link_length in links:
        box = _rotated_box(0.0, link_length, -half_width, half_width, angle, x, y)
        canvas.polygon(box, ACROBOT_LINK)
        canvas.circle(int(x), int(y), int(half_width), ACROBOT_JOINT)
    return canvas.pixels()


def _pendulum_frame(state: Any, params: Any, supersample: int) -> np.ndarray:
    size = PENDULUM_SIZE[0]
    scale = size / (2 * 2.2)  # Gymnasium's view: +-2.2 m around the pivot
    offset = size // 2
    rod_length, rod_width = 1.0 * scale, 0.2 * scale  # drawn 1 m long whatever params.l is
    # theta = 0 points straight up; angles are counter-clockwise.
    angle = float(state.theta) + math.pi / 2
    canvas = _Canvas(PENDULUM_SIZE, supersample)
    canvas.polygon(
        _rotated_box(0.0, rod_length, -rod_width / 2, rod_width / 2, angle, offset, offset),
        PENDULUM_ROD,
    )
    canvas.circle(offset, offset, int(rod_width / 2), PENDULUM_ROD)
    end_x = int(offset + rod_length * math.cos(angle))
    end_y = int(offset + rod_length * math.sin(angle))
    canvas.circle(end_x, end_y, int(rod_width / 2), PENDULUM_ROD)
    torque = float(state.last_u)
    if torque != 0.0:
        _torque_arrow(canvas, offset, offset, scale * abs(torque) / 4, clockwise=torque < 0)
    canvas.circle(offset, offset, int(0.05 * scale), BLACK)
    return canvas.pixels()


def _torque_arrow(canvas: _Canvas, x: float, y: float, radius: float, clockwise: bool) -> None:
    """Gymnasium's torque picture, drawn: an arc from 12 o'clock round 260 degrees, ending in
    an arrowhead, clockwise for negative torque; its size (radius) grows with |torque|."""
    turn = -1.0 if clockwise else 1.0
    angles = [math.pi / 2 + turn * math.radians(t) for t in range(0, 261, 5)]
    width = max(1.0, 0.07 * radius)
    canvas.polyline([(x + radius * math.cos(a), y + radius * math.sin(a)) for a in angles],
                    BLACK, width)
    end = angles[-1]
    tip_x, tip_y = x + radius * math.cos(end), y + radius * math.sin(end)
    # along the motion (the tangent) and across it (the radius)
    along = (-turn * math.sin(end), turn * math.cos(end))
    across = (math.cos(end), math.sin(end))
    head = 0.35 * radius
    canvas.polygon(
        [
            (tip_x + along[0] * head, tip_y + along[1] * head),
            (tip_x + across[0] * head / 2, tip_y + across[1] * head / 2),
            (tip_x - across[0] * head / 2, tip_y - across[1] * head / 2),
        ],
        BLACK,
    )


def _hill_height(position: np.ndarray | float) -> np.ndarray | float:
    return np.sin(3 * np.asarray(position)) * 0.45 + 0.55


def _mountain_car_frame(state: Any, params: Any, supersample: int) -> np.ndarray:
    width = MOUNTAIN_CAR_SIZE[0]
    min_position, max_position = float(params.min_position), float(params.max_position)
    scale = width / (max_position - min_position)
    car_width, car_height, clearance = 40.0, 20.0, 10.0
    canvas = _Canvas(MOUNTAIN_CAR_SIZE, supersample)
    xs = np.linspace(min_position, max_position, 100)
    canvas.polyline(list(zip((xs - min_position) * scale, _hill_height(xs) * scale)), BLACK)
    position = float(state.position)
    # Gymnasium tilts the car by cos(3 x) radians (not the slope's angle); so do we.
    tilt = math.cos(3 * position)
    car_x = (position - min_position) * scale
    car_y = clearance + float(_hill_height(position)) * scale
    canvas.polygon(
        _rotated_box(-car_width / 2, car_width / 2, 0.0, car_height, tilt, car_x, car_y), BLACK
    )
    for wheel_offset in (car_width / 4, -car_width / 4):
        wheel_x = int(car_x + wheel_offset * math.cos(tilt))
        wheel_y = int(car_y + wheel_offset * math.sin(tilt))
        canvas.circle(wheel_x, wheel_y, int(car_height / 2.5), CAR_WHEEL)
    flag_x = int((float(params.goal_position) - min_position) * scale)
    flag_y1 = int(float(_hill_height(float(params.goal_position))) * scale)
    flag_y2 = flag_y1 + 50
    canvas.line((flag_x, flag_y1), (flag_x, flag_y2), BLACK)
    canvas.polygon([(flag_x, flag_y2), (flag_x, flag_y2 - 10), (flag_x + 25, flag_y2 - 5)], GOAL_FLAG)
    return canvas.pixels()


_DRAWERS = {
    "CartPole-v1": _cartpole_frame,
    "Acrobot-v1": _acrobot_frame,
    "Pendulum-v1": _pendulum_frame,
    "MountainCar-v0": _mountain_car_frame,
    "MountainCarContinuous-v0": _mountain_car_frame,
}


# Frames per second of a GIF by default: Gymnasium's `metadata["render_fps"]` for each env.
_FPS = {
    "CartPole-v1": 50.0,
    "Acrobot-v1": 15.0,
    "Pendulum-v1": 30.0,
    "MountainCar-v0": 30.0,
    "MountainCarContinuous-v0": 30.0,
}


def renderable_ids() -> tuple[str, ...]:
    """The environment ids `render_frame` can draw."""
    return tuple(_DRAWERS)


def default_fps(env_id: str) -> float:
    """The GIF frame rate for `env_id`: Gymnasium's render_fps (CartPole 50, Acrobot 15,
    Pendulum and both MountainCars 30)."""
    _drawer(env_id)
    return _FPS[env_id]


BRAX_REFUSAL = "rljax does not draw Brax environments (Brax's brax.io.html renders its states)"


def _drawer(env_id: str):
    if env_id.startswith("brax/"):
        raise ValueError(f"cannot render {env_id!r}: {BRAX_REFUSAL}")
    if env_id not in _DRAWERS:
        raise ValueError(
            f"cannot render {env_id!r}: rljax draws " + ", ".join(repr(i) for i in _DRAWERS)
        )
    return _DRAWERS[env_id]


def _make(env_id: str) -> tuple[Any, Any]:
    from rljax.envs import make

    return make(env_id)


def _default_params(env_id: str) -> Any:
    return _make(env_id)[1]


def render_frame(env_id: str, state: Any, params: Any = None, supersample: int = 2) -> np.ndarray:
    """uint8[H, W, 3] picture of one (unbatched) env state: CartPole and MountainCar 400x600,
    Acrobot and Pendulum 500x500.

    `params` (the env's EnvParams; defaults when None) sets the geometry: CartPole's
    x_threshold and pole length, Acrobot's link lengths, MountainCar's track and goal.
    Pendulum draws its last torque (`state.last_u`) as a curved arrow, as Gymnasium does. `supersample` is the anti-aliasing
    factor (1 draws hard edges).
    """
    drawer = _drawer(env_id)
    if params is None:
        params = _default_params(env_id)
    return drawer(jax.device_get(state), jax.device_get(params), int(supersample))


def render_frames(env_id: str, states: Any, params: Any = None, supersample: int = 2) -> np.ndarray:
    """uint8[T, H, W, 3]: `render_frame` for each of T states stacked along their leading axis."""
    drawer = _drawer(env_id)
    if params is None:
        params = _default_params(env_id)
    states, params = jax.device_get(states), jax.device_get(params)
    count = len(jax.tree.leaves(states)[0])
    frames = None
    for t in range(count):
        frame = drawer(jax.tree.map(lambda leaf: leaf[t], states), params, supersample)
        if frames is None:
            frames = np.empty((count, *frame.shape), np.uint8)
        frames[t] = frame
    return frames


@partial(jax.jit, static_argnames=("env_id", "act", "num_steps"))
def rollout_states(
    key: jax.Array, env_id: str, act: Act, policy_params: Any, num_steps: int, env_params: Any
) -> tuple[Any, jax.Array, jax.Array]:
    """One episode of one environment under `act`, as a `lax.scan` of `num_steps` steps.

    No auto-reset: once the episode ends (terminated or truncated) the scan holds its last
    state. Returns (states with leaves [num_steps + 1, ...] starting with the reset state,
    length int32 = steps the episode took (capped at num_steps), episode return).
    Frames `states[: length + 1]` show the episode from reset to its final state.
    """
    env, _ = _make(env_id)
    reset_key, run_key = jax.random.split(key)
    obs, state = env.reset(reset_key, env_params)

    def one_step(carry, step_key):
        state, obs, done, total = carry
        act_key, env_key = jax.random.split(step_key)
        action = act(policy_params, obs[None], act_key)[0]
        next_obs, next_state, reward, terminated, _ = env.step_env(
            env_key, state, action, env_params
        )
        ended = terminated | env.is_truncated(next_state, env_params)
        # After the end, hold the final state: nothing past it belongs to this episode.
        next_state = jax.tree.map(lambda old, new: jnp.where(done, old, new), state, next_state)
        next_obs = jnp.where(done, obs, next_obs)
        total = total + jnp.where(done, 0.0, reward).astype(total.dtype)
        return (next_state, next_obs, done | ended, total), (next_state, done)

    init = (state, obs, jnp.array(False), jnp.zeros((), jnp.result_type(float)))
    (_, _, _, total), (states, done_before) = jax.lax.scan(
        one_step, init, jax.random.split(run_key, num_steps)
    )
    states = jax.tree.map(lambda first, rest: jnp.concatenate([first[None], rest]), state, states)
    length = jnp.sum(~done_before).astype(jnp.int32)
    return states, length, total


def rollout_frames(
    key: jax.Array,
    env_id: str,
    act: Act,
    policy_params: Any,
    num_steps: int | None = None,
    env_params: Any = None,
    supersample: int = 2,
) -> np.ndarray:
    """uint8[T, H, W, 3]: one episode under `act` (at most `num_steps` steps, default the env's
    time limit), from the reset state to the final state, so T = episode length + 1.

    `act(params, obs [N, ...], key) -> action` (int32[N] for a Discrete action space, float[N, d]
    for a Box, e.g. an algorithm's `act`) is called with N = 1 (the signature
    `rljax.core.evaluate.episode_returns` uses). The episode runs jitted; frames are drawn on host.
    """
    _drawer(env_id)
    if env_params is None:
        env_params = _default_params(env_id)
    if num_steps is None:
        num_steps = int(env_params.max_steps_in_episode)
    if num_steps < 1:
        raise ValueError(f"num_steps must be a positive integer, got {num_steps}")
    states, length, _ = rollout_states(key, env_id, act, policy_params, int(num_steps), env_params)
    length = int(length)
    episode = jax.tree.map(lambda leaf: leaf[: length + 1], states)
    return render_frames(env_id, episode, env_params, supersample)


def random_act(space: Any) -> Act:
    """An `act` of uniformly random actions (for sample GIFs and tests).

    `space`: a number of actions n or a gymnax `Discrete(n)` (int32[N] actions in 0..n-1), or
    a 1-D gymnax `Box` with finite bounds (float[N, d] actions uniform between them).
    """
    from rljax.envs._gymnax import spaces

    if isinstance(space, spaces.Box):
        if len(space.shape) != 1:
            raise ValueError(f"random_act needs a 1-D Box, got shape {space.shape}")
        low = np.broadcast_to(np.asarray(space.low, np.float64), space.shape)
        high = np.broadcast_to(np.asarray(space.high, np.float64), space.shape)
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValueError("random_act needs a Box with finite bounds")

        def act_box(params: Any, obs: jax.Array, key: jax.Array) -> jax.Array:
            dtype = jnp.result_type(float)
            shape = (obs.shape[0], *space.shape)
            low_, high_ = jnp.asarray(low, dtype), jnp.asarray(high, dtype)
            return jax.random.uniform(key, shape, dtype, low_, high_)

        return act_box
    num_actions = int(space.n) if isinstance(space, spaces.Discrete) else int(space)

    def act(params: Any, obs: jax.Array, key: jax.Array) -> jax.Array:
        return jax.random.randint(key, (obs.shape[0],), 0, num_actions)

    return act


def save_gif(frames: np.ndarray, path: str | os.PathLike, fps: float = 50) -> Path:
    """Write uint8[T, H, W, 3] frames as a looping GIF at `fps` (atomically); returns the path.

    GIF stores delays in hundredths of a second, so 50 fps (CartPole's 0.02 s step) is
    exact and browsers play faster rates slower. Pillow merges identical consecutive frames
    into one longer frame.
    """
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8 or len(frames) == 0:
        raise ValueError(
            f"frames must be uint8[T >= 1, H, W, 3], got {frames.dtype}{list(frames.shape)}"
        )
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    # One palette for the whole GIF, from a few frames spread over it: the scenes use few colours.
    sample = frames[:: max(1, len(frames) // 8)]
    palette = Image.fromarray(np.concatenate(list(sample), axis=0)).quantize(
        colors=256, method=Image.Quantize.MEDIANCUT
    )
    images = [
        Image.fromarray(frame).quantize(palette=palette, dither=Image.Dither.NONE)
        for frame in frames
    ]
    duration = max(10, int(round(1000.0 / fps / 10.0)) * 10)

    def write(file) -> None:
        images[0].save(
            file, format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0
        )

    return atomic_write(path, write)


def save_frame(frame: np.ndarray, path: str | os.PathLike) -> Path:
    """Write one uint8[H, W, 3] frame as a PNG (atomically); returns the path."""
    image = Image.fromarray(np.asarray(frame, dtype=np.uint8))
    return atomic_write(path, lambda file: image.save(file, format="PNG"))


__all__ = [
    "render_frame",
    "render_frames",
    "rollout_states",
    "rollout_frames",
    "random_act",
    "save_gif",
    "save_frame",
    "renderable_ids",
    "default_fps",
]
