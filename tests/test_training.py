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
