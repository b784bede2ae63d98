"""rljax.core.training.scan_iterations: random numbers drawn ahead in blocks, as if drawn one by one."""

import os

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rljax.core import training



def toy(draws_seen):
    """A run whose iteration adds a uniform drawn from a key chain to a running sum.

    One iteration at a time: key, use = split(key); total += uniform(use). `draw` makes the
    same numbers for `count` iterations ahead (the key after each included)."""

    def iteration(state, drawn):
        key_after, value = drawn
        total = state["total"] + value
        return {"key": key_after, "total": total}, {"total": total}

    def draw(state, count):
        draws_seen.append(count)

        def advance(key, _):
            key, use = jax.random.split(key)
            return key, (key, use)

        _, (keys_after, uses) = jax.lax.scan(advance, state["key"], None, length=count)
        return keys_after, jax.vmap(jax.random.uniform)(uses)

    return iteration, draw


def one_at_a_time(key, num_iterations):
    """The same run by hand: a Python loop drawing as it goes."""
    total, totals = 0.0, []
    for _ in range(num_iterations):
        key, use = jax.random.split(key)
        total = total + float(jax.random.uniform(use))
        totals.append(total)
    return key, np.asarray(totals, np.float32)


@pytest.mark.parametrize("block_size", [1, 4, 7, 64])
def test_drawn_blocks_give_the_numbers_drawn_one_by_one(block_size):
    iteration, draw = toy([])
    state = {"key": jax.random.key(0), "total": jnp.zeros(())}
    final, metrics = jax.jit(lambda s: training.scan_iterations(
        iteration, s, 10, draw=draw, block_size=block_size))(state)
    key, totals = one_at_a_time(jax.random.key(0), 10)
    np.testing.assert_allclose(metrics["total"], totals, rtol=1e-6)
    np.testing.assert_array_equal(jax.random.key_data(final["key"]), jax.random.key_data(key))


@pytest.mark.bitwise_across_programs
def test_a_run_cut_into_calls_is_the_whole_run():
    """The key after each iteration is carried, so numbers drawn ahead past the end of a call
    are simply dropped and the next call draws them again."""
    iteration, draw = toy([])
    state = {"key": jax.random.key(1), "total": jnp.zeros(())}
    run = jax.jit(lambda s, n: training.scan_iterations(iteration, s, n, draw=draw, block_size=4),
                  static_argnums=1)
    whole_state, whole = run(state, 11)
    parts, s = [], state
    for n in (3, 5, 3):
        s, m = run(s, n)
        parts.append(m["total"])
    np.testing.assert_array_equal(np.concatenate(parts), whole["total"])
    np.testing.assert_array_equal(jax.random.key_data(s["key"]), jax.random.key_data(whole_state["key"]))


def test_draws_happen_once_per_block():
    """10 iterations in blocks of 4 draw 3 times, at iterations 0, 4 and 8 (each time for 4
    iterations; the last block's extra numbers go unused)."""
    iteration, draw = toy([])
    state = {"key": jax.random.key(2), "total": jnp.zeros(())}
    executed = []

    def counting(s, count):
        drawn = draw(s, count)
        jax.debug.callback(lambda total: executed.append(float(total)), s["total"])
        return drawn

    _, metrics = jax.jit(lambda s: training.scan_iterations(
        iteration, s, 10, draw=counting, block_size=4))(state)
    jax.effects_barrier()
    totals = np.asarray(metrics["total"])
    # drawn from the state before iterations 0, 4 and 8: running totals 0, totals[3], totals[7]
    np.testing.assert_allclose(executed, [0.0, totals[3], totals[7]], rtol=1e-6)


def test_a_block_never_exceeds_the_run():
    seen = []
    iteration, draw = toy(seen)
    state = {"key": jax.random.key(3), "total": jnp.zeros(())}
    training.scan_iterations(iteration, state, 3, draw=draw, block_size=64)
    assert set(seen) == {3}


@pytest.mark.bitwise_across_programs
def test_a_bitwise_across_programs_test_runs_under_the_fusion_emitters():
    # tests/conftest.py: the suite compiles with XLA's legacy emitters, except for these tests
    assert "--xla_cpu_use_fusion_emitters=false" not in os.environ.get("XLA_FLAGS", "").split()


def test_norm_is_finite_flags_a_nan_an_inf_or_an_overflowing_sum_of_squares_and_skips_ints():
    from rljax.core.training import norm_is_finite

    finite = {"w": jnp.array([[3.0, -4.0]]), "b": jnp.array([1e18]), "count": jnp.array(7, jnp.int32)}
    assert bool(norm_is_finite(finite))
    for bad in (jnp.nan, jnp.inf, -jnp.inf, 3e19):  # 3e19 squared overflows float32
        assert not bool(norm_is_finite({**finite, "b": jnp.array([bad])})), bad
    assert bool(norm_is_finite({"count": jnp.array(7, jnp.int32)}))


@pytest.mark.parametrize("num_iterations, target_chunks, expected", [
    (12, 3, [4] * 3),         # 4 divides 12: one program
    (10, 3, [2] * 5),         # ideal 3; divisors 1, 2, 5 within [1, 6]: 2 is the closest
    (30, 7, [3] * 10),        # ideal 4; 3 and 5 tie, the smaller wins
    (2, 5, [1, 1]),           # fewer iterations than chunks: one iteration a chunk
    (97, 10, [10] * 9 + [7]),  # a prime: no divisor in [4, 18], so equal chunks and a rest
    (1, 1, [1]),
    (111, 12, [10] * 11 + [1]),  # ideal 9, window [4, 18]; 3 (= 111 / 37) lies below it
    (77, 19, [7] * 11),          # ideal 4, window [2, 8]; 7 = 2 x 4 - 1, inside the top edge
    (143, 26, [6] * 23 + [5]),   # ideal 5, window [2, 10]; 11 = 2 x 5 + 1, just above it
])
def test_chunk_sizes_pick_the_divisor_nearest_the_ideal_size_or_equal_chunks_and_a_rest(
        num_iterations, target_chunks, expected):
    assert training.chunk_sizes(num_iterations, target_chunks) == expected


@pytest.mark.parametrize("num_iterations, target_chunks", [(0, 3), (5, 0), (-1, 2)])
def test_chunk_sizes_refuse_a_count_below_one(num_iterations, target_chunks):
    with pytest.raises(ValueError, match="must be >= 1"):
        training.chunk_sizes(num_iterations, target_chunks)


def test_guarded_gradient_step_hands_the_parameters_to_the_optimizer():
    """Decoupled weight decay reads the parameters: with a zero loss, one step of
    add_decayed_weights(0.5) then sgd(1.0) moves w to w - 0.5 w."""
    import optax

    params = {"w": jnp.array([2.0, -4.0])}
    optimizer = optax.chain(optax.add_decayed_weights(0.5), optax.sgd(1.0))

    def loss_fn(p):
        return jnp.sum(p["w"] * 0.0), None

    new, _, diverged, loss, _ = training.guarded_gradient_step(
        loss_fn, optimizer, params, optimizer.init(params), jnp.array(False))
    chex.assert_trees_all_close(new, {"w": jnp.array([1.0, -2.0])})
    assert not bool(diverged) and float(loss) == 0.0


def test_linear_decay_is_float_even_for_an_integer_value():
    """float[] as documented: an integer learning rate (a user's `1`) decays, or stays, as a float."""
    for anneal in (False, True):
        assert training.linear_decay(3, jnp.array(0), 10, anneal=anneal).dtype == jnp.result_type(float)
    assert float(training.linear_decay(2.0, jnp.array(5), 10)) == 1.0
    assert float(training.linear_decay(2.0, jnp.array(5), 10, anneal=False)) == 2.0


def test_a_step_with_a_finite_loss_and_an_infinite_gradient_is_discarded():
    """loss sqrt(w) at w = 0: the loss is 0, its gradient +inf. The step must not be taken and
    the run is flagged as diverged, from the gradients alone."""
    import optax

    params = {"w": jnp.array([0.0, 1.0])}
    optimizer = optax.adam(0.1)

    def loss_fn(p):
        return jnp.sum(jnp.sqrt(p["w"])), None

    opt_state = optimizer.init(params)
    new, new_opt_state, diverged, loss, _ = training.guarded_gradient_step(
        loss_fn, optimizer, params, opt_state, jnp.array(False))
    assert np.isfinite(float(loss)) and bool(diverged)
    chex.assert_trees_all_equal(new, params)
    chex.assert_trees_all_equal(new_opt_state, opt_state)


def _adam_by_hand(grads, lr, clip=None, decay_steps=None, b1=0.9, b2=0.999, eps=1e-8):
    """Adam's updates in float64 numpy, after a global-norm clip to `clip`, with the rate
    lr x max(0, 1 - k / decay_steps) after k updates."""
    m = v = np.zeros_like(np.asarray(grads[0], np.float64))
    updates = []
    for t, g in enumerate(grads, 1):
        g = np.asarray(g, np.float64)
        if clip is not None:
            g = g * min(1.0, clip / np.linalg.norm(g))
        m, v = b1 * m + (1 - b1) * g, b2 * v + (1 - b2) * g * g
        rate = lr if decay_steps is None else lr * max(0.0, 1 - (t - 1) / decay_steps)
        updates.append(-rate * (m / (1 - b1 ** t)) / (np.sqrt(v / (1 - b2 ** t)) + eps))
    return updates


@pytest.mark.parametrize("max_grad_norm, decay_steps", [(None, None), (0.5, None), (2.0, 4), (0.0, None)])
def test_adam_clips_the_global_norm_only_when_asked_then_takes_adams_steps(max_grad_norm, decay_steps):
    """Gradients of norm 5, 0.5 and 1: Adam alone is blind to one common scale, not to a clip
    that shrinks only some steps, so each setting gives its own updates."""
    grads = [np.array([3.0, 4.0]), np.array([0.3, -0.4]), np.array([0.0, 1.0])]
    kwargs = {} if max_grad_norm is None else {"max_grad_norm": max_grad_norm}
    optimizer = training.adam(0.1, decay_steps=decay_steps, **kwargs)
    params = jnp.zeros(2)
    state = optimizer.init(params)
    clip = max_grad_norm if max_grad_norm else None  # the default and 0 do not clip
    expected = _adam_by_hand(grads, 0.1, clip, decay_steps)
    for g, want in zip(grads, expected):
        update, state = optimizer.update(jnp.asarray(g, jnp.float32), state, params)
        np.testing.assert_allclose(np.asarray(update), want, rtol=1e-5, atol=1e-7)
    if clip is not None:  # the clip changed the updates: the test can tell it from none
        unclipped = _adam_by_hand(grads, 0.1, None, decay_steps)
        assert not np.allclose(expected[-1], unclipped[-1], rtol=1e-3)


def test_all_finite_reads_every_float_leaf_of_every_tree_and_is_true_without_any():
    finite = {"w": jnp.array([1.0, -2.0]), "count": jnp.array(3, jnp.int32)}
    assert bool(training.all_finite(finite, {"b": jnp.zeros(2)}))
    for bad in (jnp.nan, jnp.inf):
        assert not bool(training.all_finite(finite, {"b": jnp.array([0.0, bad])})), bad
    assert bool(training.all_finite({"count": jnp.array(3, jnp.int32)}))  # no float leaf at all
    assert bool(training.all_finite())


@pytest.mark.parametrize("drawn", [False, True], ids=["inputs-none", "inputs-drawn"])
@pytest.mark.parametrize("num_iterations, expected", [
    (7, list(range(7))),                                   # at most 100: every iteration
    (250, list(range(2, 250, 3)) + [249]),                  # every ceil(250 / 100) = 3rd, and the last
])
def test_progress_sees_every_kth_iteration_and_the_last(num_iterations, expected, drawn):
    """With `draw` too: inputs drawn for blocks of 4 iterations ahead reach each iteration as
    drawn one at a time (here the iteration's own index), and the progress is the same."""
    assert training.PROGRESS_UPDATES == 100
    seen = []

    def iteration(state, inputs=None):
        metrics = {"index": state, "vector": jnp.zeros(2)}  # only scalars are reported
        if inputs is not None:
            metrics["input"] = inputs
        return state + 1, metrics

    def progress(metrics):
        assert set(metrics) == ({"index", "input"} if drawn else {"index"})
        seen.append(int(metrics["index"]))

    draw = (lambda state, count: state + jnp.arange(count)) if drawn else None
    run = jax.jit(lambda s: training.scan_iterations(iteration, s, num_iterations, progress,
                                                     draw, block_size=4))
    state, metrics = run(jnp.array(0))
    jax.effects_barrier()
    assert int(state) == num_iterations and metrics["index"].shape == (num_iterations,)
    assert sorted(seen) == expected
    if drawn:
        np.testing.assert_array_equal(metrics["input"], np.arange(num_iterations))
