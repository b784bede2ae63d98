"""Conventions every `train` shares: the divergence rule and metric helpers."""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp


def all_finite(*trees: Any) -> jax.Array:
    """bool[]: every floating-point leaf of every tree is finite."""
    flags = [
        jnp.all(jnp.isfinite(leaf))
        for tree in trees
        for leaf in jax.tree.leaves(tree)
        if jnp.issubdtype(jnp.asarray(leaf).dtype, jnp.inexact)
    ]
    if not flags:
        return jnp.array(True)
    return jnp.stack(flags).all()


def select_tree(pred: jax.Array, on_true: Any, on_false: Any) -> Any:
    """Leafwise `where(pred, on_true, on_false)` for two trees of the same structure."""
    return jax.tree.map(lambda a, b: jnp.where(pred, a, b), on_true, on_false)


def guarded_update(diverged: jax.Array, finite: jax.Array, new: Any, old: Any) -> tuple[Any, jax.Array]:
    """The divergence rule: keep `new` only while no non-finite value has ever been seen.

    Returns (the state to carry, the updated `diverged` flag). Once diverged, a run keeps its
    last finite state for good, so its neighbours in a vmapped sweep are unaffected.
    """
    diverged = jnp.logical_or(diverged, jnp.logical_not(finite))
    return select_tree(diverged, old, new), diverged


# At most this many progress callbacks per `run` call and member: each is a host round trip,
# and one per iteration made a short PPO run three times slower.
PROGRESS_UPDATES = 100


def scan_iterations(
    iteration: Callable[[Any], tuple[Any, dict]],
    state: Any,
    num_iterations: int,
    progress: Callable[[dict], Any] | None = None,
) -> tuple[Any, dict]:
    """Run `iteration(state) -> (state, metrics)` `num_iterations` times as one `lax.scan`.

    Returns the final state and the metrics stacked to leading axis [num_iterations]. If
    `progress` is given, it receives the scalar (0-d) metrics of every k-th iteration and of the
    last one (k = ceil(num_iterations / PROGRESS_UPDATES)) on the host through
    `jax.debug.callback`; that changes no result. Under vmap the callback runs once per member,
    so S seeds make up to S x 100 host calls; and jax never writes a program with a host
    callback to the persistent compilation cache (the CLI drives its progress from the host
    between chunks instead, see `chunk_sizes`).
    """
    every = max(1, -(-num_iterations // PROGRESS_UPDATES))

    def body(state: Any, index: jax.Array):
        state, metrics = iteration(state)
        if progress is not None:
            scalars = {k: v for k, v in metrics.items() if jnp.ndim(v) == 0}
            report = jnp.logical_or(index % every == every - 1, index == num_iterations - 1)
            jax.lax.cond(
                report, lambda m: jax.debug.callback(progress, m), lambda m: None, scalars
            )
        return state, metrics

    return jax.lax.scan(body, state, jnp.arange(num_iterations))


def chunk_sizes(num_iterations: int, target_chunks: int) -> list[int]:
    """Iterations per host call when a run is driven in about `target_chunks` calls.

    Every chunk has the same size where a divisor of `num_iterations` lies within a factor of
    two of `num_iterations / target_chunks`, so one compiled program serves the whole run;
    otherwise equal chunks and one shorter last chunk (two programs). Sums to `num_iterations`.
    """
    if num_iterations < 1 or target_chunks < 1:
        raise ValueError(f"num_iterations and target_chunks must be >= 1, got {num_iterations}, {target_chunks}")
    ideal = max(1, num_iterations // target_chunks)
    divisors = [d for d in range(max(1, ideal // 2), min(num_iterations, 2 * ideal) + 1)
                if num_iterations % d == 0]
    if divisors:
        size = min(divisors, key=lambda d: (abs(d - ideal), d))
        return [size] * (num_iterations // size)
    size = -(-num_iterations // target_chunks)
    full, rest = divmod(num_iterations, size)
    return [size] * full + ([rest] if rest else [])
