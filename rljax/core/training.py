"""Conventions every `train` shares: the divergence rule and metric helpers."""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp


def _float_leaves(*trees: Any) -> list[jax.Array]:
    """The floating-point leaves of `trees`, in order."""
    return [
        leaf
        for tree in trees
        for leaf in jax.tree.leaves(tree)
        if jnp.issubdtype(jnp.asarray(leaf).dtype, jnp.inexact)
    ]


def all_finite(*trees: Any) -> jax.Array:
    """bool[]: every floating-point leaf of every tree is finite."""
    flags = [jnp.all(jnp.isfinite(leaf)) for leaf in _float_leaves(*trees)]
    if not flags:
        return jnp.array(True)
    return jnp.stack(flags).all()


def sum_is_finite(tree: Any) -> jax.Array:
    """bool[]: the sum of every entry of every floating-point leaf is finite.

    False whenever an entry is NaN or infinite (and when the sum overflows, which for a
    gradient is a divergence too); one pass over the data, where a norm takes two (squares,
    then their sum).
    """
    sums = [jnp.sum(leaf) for leaf in _float_leaves(tree)]
    return jnp.isfinite(sum(sums)) if sums else jnp.array(True)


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


# Iterations whose random numbers `scan_iterations` draws in one go when given `draw`.
DRAW_BLOCK = 64


def scan_iterations(
    iteration: Callable[..., tuple[Any, dict]],
    state: Any,
    num_iterations: int,
    progress: Callable[[dict], Any] | None = None,
    draw: Callable[[Any, int], Any] | None = None,
    block_size: int | None = None,
) -> tuple[Any, dict]:
    """Run `iteration(state) -> (state, metrics)` `num_iterations` times as one `lax.scan`.

    Returns the final state and the metrics stacked to leading axis [num_iterations]. If
    `progress` is given, it receives the scalar (0-d) metrics of every k-th iteration and of the
    last one (k = ceil(num_iterations / PROGRESS_UPDATES)) on the host through
    `jax.debug.callback`; that changes no result. Under vmap the callback runs once per member,
    so S seeds make up to S x 100 host calls; and jax never writes a program with a host
    callback to the persistent compilation cache (the CLI drives its progress from the host
    between chunks instead, see `chunk_sizes`).

    With `draw(state, count) -> inputs` (leaves [count, ...]: the random numbers of the next
    `count` iterations, exactly as they would be drawn one iteration at a time, the state's key
    after each included), the body is `iteration(state, inputs[i])` and the inputs are drawn
    `block_size` (default `DRAW_BLOCK`) iterations at a time, inside the scan. On a CPU every
    random draw is a small loop of its own, so this takes most of the draws out of the
    per-iteration body; a run's results do not depend on the block size or on where a run is
    cut into calls.
    """
    every = max(1, -(-num_iterations // PROGRESS_UPDATES))

    def report(index: jax.Array, metrics: dict) -> None:
        if progress is not None:
            scalars = {k: v for k, v in metrics.items() if jnp.ndim(v) == 0}
            due = jnp.logical_or(index % every == every - 1, index == num_iterations - 1)
            jax.lax.cond(due, lambda m: jax.debug.callback(progress, m), lambda m: None, scalars)

    if draw is None:

        def body(state: Any, index: jax.Array):
            state, metrics = iteration(state)
            report(index, metrics)
            return state, metrics

        return jax.lax.scan(body, state, jnp.arange(num_iterations))

    block = max(1, min(DRAW_BLOCK if block_size is None else block_size, num_iterations))

    def drawn_body(carry: tuple[Any, Any], index: jax.Array):
        state, drawn = carry
        slot = index % block
        drawn = jax.lax.cond(slot == 0, lambda s, d: draw(s, block), lambda s, d: d, state, drawn)
        state, metrics = iteration(state, jax.tree.map(lambda x: x[slot], drawn))
        report(index, metrics)
        return (state, drawn), metrics

    # The cond fills the first block too (index 0), so the draw is compiled once, not also
    # before the scan: the buffer starts as zeros of its shapes, never read before that fill.
    shapes = jax.eval_shape(lambda s: draw(s, block), state)
    empty = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
    (state, _), metrics = jax.lax.scan(drawn_body, (state, empty), jnp.arange(num_iterations))
    return state, metrics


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
