"""Conventions every `train` shares: the divergence rule, the scan over iterations, minibatch
epochs and the chunking of a run into host calls."""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
import optax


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


def norm_is_finite(tree: Any) -> jax.Array:
    """bool[]: the squared global norm (optax's) of the floating-point leaves is finite.

    False whenever an entry is NaN or infinite (and when the sum of squares overflows, past
    about 1e19 an entry in float32, which for a gradient is a divergence too). The squared
    norm, not the entries' sum: it is exactly the expression `optax.clip_by_global_norm`
    computes (`optax.tree.norm(updates, squared=True)`), so XLA computes it once for both;
    and XLA:CPU rewrites the sum of a dense layer's kernel gradient, sum(x) . sum(delta), into
    slow reductions over the activations (PQN's step: 20% of its time;
    benchmarks/probes/profile_thunks.py shows them).
    """
    leaves = _float_leaves(tree)
    return jnp.isfinite(optax.tree.norm(leaves, squared=True)) if leaves else jnp.array(True)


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


def adam(
    learning_rate: Any, max_grad_norm: float = 0.0, decay_steps: int | None = None
) -> optax.GradientTransformation:
    """Adam (optax defaults) with `learning_rate` (a float or a traced Config leaf), after a
    global-norm clip where `max_grad_norm` > 0; with `decay_steps` the rate after k updates is
    learning_rate x max(0, 1 - k / decay_steps) (PureJaxRL's LR_LINEAR_DECAY, in updates)."""
    rate = learning_rate
    if decay_steps is not None:

        def rate(count):
            return learning_rate * jnp.maximum(0.0, 1.0 - count / decay_steps)

    optimizer = optax.adam(rate)
    if max_grad_norm > 0:
        return optax.chain(optax.clip_by_global_norm(max_grad_norm), optimizer)
    return optimizer


def linear_decay(value: Any, step: jax.Array, num_steps: int, anneal: bool = True) -> jax.Array:
    """float[]: `value`·(1 - step/num_steps) at `step` (0-based) with `anneal`, else `value`.

    Computed from the step counter in the state, so a run cut into chunks follows the same
    schedule as a whole one, and `value` may be a vmapped Config leaf.
    """
    if not anneal:
        return jnp.asarray(value, jnp.result_type(float))
    fraction = 1.0 - step / num_steps
    return (value * fraction).astype(jnp.result_type(float))


def shuffled_minibatch_epochs(
    step: Callable[[Any, Any], tuple[Any, Any]],
    carry: Any,
    batch: Any,
    key: jax.Array,
    num_epochs: int,
    num_minibatches: int,
) -> tuple[Any, Any]:
    """`num_epochs` passes over `batch` (leaves [B, ...]), each a fresh shuffle cut into
    `num_minibatches` minibatches [B / num_minibatches, ...], with `step(carry, minibatch) ->
    (carry, aux)` on each in turn: two nested `lax.scan`s. Returns (carry, aux with leading axes
    [num_epochs, num_minibatches]). Every epoch's permutation is drawn from `key` up front: one
    random draw per call instead of one per epoch.
    """
    batch_size = jax.tree.leaves(batch)[0].shape[0]

    def epoch(carry: Any, permutation: jax.Array):
        minibatches = jax.tree.map(
            lambda x: x[permutation].reshape((num_minibatches, -1) + x.shape[1:]), batch
        )
        return jax.lax.scan(step, carry, minibatches)

    permutations = jax.vmap(lambda k: jax.random.permutation(k, batch_size))(
        jax.random.split(key, num_epochs)
    )
    return jax.lax.scan(epoch, carry, permutations)


def guarded_gradient_step(
    loss_fn: Callable[..., tuple[jax.Array, Any]],
    optimizer: optax.GradientTransformation,
    params: Any,
    opt_state: Any,
    diverged: jax.Array,
    *args: Any,
) -> tuple[Any, Any, jax.Array, jax.Array, Any]:
    """One optimizer step on `loss_fn(params, *args) -> (loss float[], aux)` under the divergence
    rule (`guarded_update`): returns (params, opt_state, diverged, loss, aux), the step kept only
    while its loss and gradients are finite and the run has not diverged."""
    (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, *args)
    updates, new_opt_state = optimizer.update(grads, opt_state, params)
    new_params = optax.apply_updates(params, updates)
    # A finite loss and finite gradients (their squared norm is finite) with finite params give
    # finite Adam updates, so this check stands for "loss, grads and new params all finite" at
    # less cost than a check of every new leaf.
    finite = jnp.logical_and(jnp.isfinite(loss), norm_is_finite(grads))
    (params, opt_state), diverged = guarded_update(
        diverged, finite, (new_params, new_opt_state), (params, opt_state)
    )
    return params, opt_state, diverged, loss, aux


def target_update(update: jax.Array, params: Any, target_params: Any, tau: Any) -> Any:
    """The target network after a step: where `update` (bool[]), tau·params + (1 - tau)·target
    (tau = 1 copies; optax.incremental_update), else the target unchanged (a `lax.cond`)."""
    return jax.lax.cond(
        update,
        lambda p, t: optax.incremental_update(p, t, tau),
        lambda p, t: t,
        params,
        target_params,
    )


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
