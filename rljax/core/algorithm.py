"""The half of the algorithm contract that every algorithm shares, written once.

An algorithm module (`rljax.algos.registry` lists the contract) keeps what is its own: `Config`,
the typed `TrainState`, its losses, `make_parts` and `iterate`. Its `run`, `train` and `evaluate`
are one-line calls of the functions here, and its `init` starts the state with `bookkeeping()`,
so the scan over iterations, `train = run(init)`, evaluation through `act` and the fields every
state carries (iterations done, the divergence flag, the last episodes' statistics) exist once.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp

from rljax.core.evaluate import episode_returns
from rljax.core.training import scan_iterations

Progress = Callable[[dict[str, jax.Array]], Any]


def bookkeeping() -> dict[str, jax.Array]:
    """The fields every TrainState starts with, zeroed: `iteration` int32[] (iterations done),
    `diverged` bool[] (the divergence rule's flag), `last_return` and `last_length` float[] (the
    mean return and length of the latest iteration in which episodes ended)."""
    dtype = jnp.result_type(float)
    return {
        "iteration": jnp.zeros((), jnp.int32),
        "diverged": jnp.zeros((), bool),
        "last_return": jnp.zeros((), dtype),
        "last_length": jnp.zeros((), dtype),
    }


def run_iterations(
    iterate: Callable[..., tuple[Any, dict]],
    parts: Any,
    state: Any,
    config: Any,
    num_iterations: int,
    progress: Progress | None = None,
    draw: Callable[[Any, int, Any, Any], Any] | None = None,
) -> tuple[Any, dict[str, jax.Array]]:
    """`num_iterations` (a Python int) calls of `iterate(state, config, parts)` as one `lax.scan`.

    Returns the final state and the metrics stacked to leading axis [num_iterations]. With
    `draw(state, count, config, parts)` (the random numbers of the next `count` iterations,
    leaves [count, ...]), the body is `iterate(state, config, parts, drawn)` and the numbers
    are drawn in blocks (`rljax.core.training.scan_iterations`, which also explains `progress`).
    Two calls of n and m iterations give bitwise the result of one call of n + m.
    """
    if draw is None:
        return scan_iterations(lambda s: iterate(s, config, parts), state, num_iterations, progress)
    return scan_iterations(
        lambda s, drawn: iterate(s, config, parts, drawn),
        state,
        num_iterations,
        progress,
        draw=lambda s, count: draw(s, count, config, parts),
    )


def train(
    init: Callable[[jax.Array, Any], Any],
    run: Callable[..., tuple[Any, dict]],
    rng: jax.Array,
    config: Any,
    progress: Progress | None = None,
) -> tuple[Any, dict[str, jax.Array]]:
    """A whole run: `run(init(rng, config), config, config.num_iterations, progress)`."""
    return run(init(rng, config), config, config.num_iterations, progress)


def evaluate(
    act: Callable[..., jax.Array],
    parts: Any,
    key: jax.Array,
    config: Any,
    state: Any,
    num_episodes: int,
    **act_options: Any,
) -> jax.Array:
    """Undiscounted returns float[num_episodes] of complete episodes in `parts.env`, acting with
    `act(config, state, obs [N, ...], key, **act_options)`. Jittable with `num_episodes` and
    the options static, and vmappable over states."""
    policy = lambda trained, obs, act_key: act(config, trained, obs, act_key, **act_options)  # noqa: E731
    return episode_returns(key, policy, state, parts.env, parts.env_params, num_episodes)
