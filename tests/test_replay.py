"""The replay buffer: circular writes, uniform sampling of filled slots, pytree behaviour."""

from __future__ import annotations

import warnings

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rljax.core import replay
from rljax.core import rollout


def _items(start: int, count: int) -> replay.Experience:
    """`count` items whose obs/next_obs/reward encode their global index start + i."""
    index = jnp.arange(start, start + count, dtype=jnp.float32)
    return replay.Experience(
        obs=jnp.stack([index, -index], axis=-1),
        action=jnp.arange(start, start + count, dtype=jnp.int32) % 2,
        reward=index,
        terminated=(jnp.arange(start, start + count) % 3 == 0),
        next_obs=jnp.stack([index + 0.5, -index], axis=-1),
    )


def _example() -> replay.Experience:
    return jax.tree.map(lambda x: x[0], _items(0, 1))


def test_init_is_empty_with_storage_shaped_like_the_example():
    buffer = replay.init(_example(), capacity=6)
    chex.assert_shape(buffer.storage.obs, (6, 2))
    chex.assert_shape(buffer.storage.action, (6,))
    assert buffer.storage.terminated.dtype == jnp.bool_
    assert buffer.capacity == 6
    assert int(buffer.size) == 0 and int(buffer.position) == 0
    assert buffer.size.dtype == jnp.int32 and buffer.position.dtype == jnp.int32


@pytest.mark.parametrize("capacity", [6, 7])  # 6: contiguous writes of 2/3; 7: wrapped scatter
def test_add_wraps_around_and_overwrites_the_oldest(capacity):
    buffer = replay.init(_example(), capacity)
    add = jax.jit(replay.add)
    written = 0
    for count in (3, 3, 3, 3) if capacity == 6 else (2, 2, 2, 2, 2):
        buffer = add(buffer, _items(written, count))
        written += count
        assert int(buffer.size) == min(written, capacity)
        assert int(buffer.position) == written % capacity
    # Slot s holds the newest item whose index is s modulo the capacity.
    expected = [max(i for i in range(written) if i % capacity == slot) for slot in range(capacity)]
    np.testing.assert_array_equal(np.asarray(buffer.storage.reward), np.array(expected, np.float32))
    np.testing.assert_array_equal(
        np.asarray(buffer.storage.next_obs[:, 0]), np.array(expected, np.float32) + 0.5
    )


def test_add_rejects_more_items_than_capacity():
    buffer = replay.init(_example(), capacity=2)
    with pytest.raises(ValueError, match="capacity"):
        replay.add(buffer, _items(0, 3))


def test_init_rejects_a_non_positive_capacity():
    with pytest.raises(ValueError, match="capacity"):
        replay.init(_example(), capacity=0)


def test_sample_draws_only_filled_slots_and_covers_them_uniformly():
    buffer = replay.add(replay.init(_example(), capacity=100), _items(10, 4))
    batch = jax.jit(replay.sample, static_argnums=2)(buffer, jax.random.key(0), 4000)
    chex.assert_shape(batch.obs, (4000, 2))
    values, counts = np.unique(np.asarray(batch.reward), return_counts=True)
    np.testing.assert_array_equal(values, [10.0, 11.0, 12.0, 13.0])
    assert counts.min() > 850  # 1000 expected per slot
    # Fields of a sampled item stay together.
    np.testing.assert_array_equal(np.asarray(batch.next_obs[:, 0]), np.asarray(batch.reward) + 0.5)


def test_buffer_is_vmappable_over_seeds_with_independent_samples():
    def one(key):
        buffer = replay.init(_example(), capacity=8)
        buffer = replay.add(buffer, _items(0, 5))
        return buffer, replay.sample(buffer, key, 16)

    buffers, batches = jax.jit(jax.vmap(one))(jax.random.split(jax.random.key(0), 3))
    chex.assert_shape(buffers.storage.obs, (3, 8, 2))
    chex.assert_shape(buffers.size, (3,))
    chex.assert_shape(batches.obs, (3, 16, 2))
    chex.assert_shape(batches.action, (3, 16))
    assert not np.array_equal(np.asarray(batches.reward[0]), np.asarray(batches.reward[1]))
    assert np.all(np.asarray(batches.reward) < 5)


def test_experience_from_transition_keeps_the_real_next_observation():
    from rljax.core.rollout import Transition

    transition = Transition(
        obs=jnp.zeros((2, 1)), action=jnp.zeros((2,), jnp.int32), reward=jnp.ones((2,)),
        terminated=jnp.array([False, True]), truncated=jnp.array([True, False]),
        next_obs=jnp.array([[7.0], [8.0]]), extras=None,
    )
    experience = replay.experience_from_transition(transition)
    np.testing.assert_array_equal(np.asarray(experience.next_obs), [[7.0], [8.0]])
    np.testing.assert_array_equal(np.asarray(experience.terminated), [False, True])


def test_experience_from_transition_keeps_every_field():
    from rljax.core.rollout import Transition

    transition = Transition(
        obs=jnp.array([[1.0], [2.0]]), action=jnp.array([3, 4], jnp.int32),
        reward=jnp.array([5.0, 6.0]), terminated=jnp.array([True, False]),
        truncated=jnp.array([False, True]), next_obs=jnp.array([[7.0], [8.0]]), extras=None,
    )
    experience = replay.experience_from_transition(transition)
    assert isinstance(experience, replay.Experience)
    expected = {"obs": [[1.0], [2.0]], "action": [3, 4], "reward": [5.0, 6.0],
                "terminated": [True, False], "next_obs": [[7.0], [8.0]]}
    for field, value in expected.items():
        np.testing.assert_array_equal(np.asarray(getattr(experience, field)), value, err_msg=field)


def test_sample_of_a_one_item_buffer_returns_only_that_item():
    buffer = replay.add(replay.init(_example(), capacity=4), _items(7, 1))
    batch = replay.sample(buffer, jax.random.key(0), 64)
    np.testing.assert_array_equal(np.asarray(batch.reward), np.full(64, 7.0, np.float32))


def test_a_buffer_of_one_array_fills_to_exactly_its_capacity():
    # The storage may be any pytree, a bare array included; adding C items at once fills it.
    buffer = replay.init(jnp.zeros((2,)), capacity=3)
    buffer = replay.add(buffer, jnp.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]))
    assert int(buffer.size) == 3 and int(buffer.position) == 0
    np.testing.assert_array_equal(np.asarray(buffer.storage), [[1, 2], [3, 4], [5, 6]])


@pytest.mark.parametrize("capacity, primitive", [(6, "dynamic_update_slice"), (7, "scatter")])
def test_add_writes_one_contiguous_slice_when_the_count_divides_the_capacity(capacity, primitive):
    buffer = replay.init(_example(), capacity)
    jaxpr = str(jax.make_jaxpr(replay.add)(buffer, _items(0, 3)))
    assert primitive in jaxpr
    other = "scatter" if primitive == "dynamic_update_slice" else "dynamic_update_slice"
    assert other not in jaxpr


@pytest.mark.parametrize("capacity", [6, 7])
def test_add_keeps_position_and_size_int32_for_a_scan_carry(capacity):
    buffer = replay.add(replay.init(_example(), capacity), _items(0, 3))
    assert buffer.position.dtype == jnp.int32 and buffer.position.shape == ()
    assert buffer.size.dtype == jnp.int32 and buffer.size.shape == ()


def test_wrapped_add_casts_items_to_the_storage_dtypes_without_a_warning():
    # capacity 7, 3 items: the scatter path. JAX warns (and will refuse) when a scatter's update
    # cannot be cast safely to the array's dtype, e.g. float into the int32 action slots.
    buffer = replay.init(_example(), capacity=7)
    items = _items(0, 3)._replace(reward=jnp.array([1.0, 2.0, 3.0], jnp.float16))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        buffer = replay.add(buffer, items)
    assert buffer.storage.action.dtype == jnp.int32 and buffer.storage.reward.dtype == jnp.float32
    np.testing.assert_array_equal(np.asarray(buffer.storage.action[:3]), [0, 1, 0])
    np.testing.assert_array_equal(np.asarray(buffer.storage.reward[:3]), [1.0, 2.0, 3.0])


def test_a_one_slot_buffer_keeps_the_newest_item():
    buffer = replay.init(_example(), capacity=1)
    for start in (4, 9):
        buffer = replay.add(buffer, _items(start, 1))
    assert int(buffer.size) == 1 and int(buffer.position) == 0
    np.testing.assert_array_equal(np.asarray(buffer.storage.reward), [9.0])


def test_indices_from_bits_are_the_words_modulo_the_fill_level():
    bits = jnp.array([0, 1, 7, 8, 2**32 - 1], jnp.uint32)
    np.testing.assert_array_equal(replay.indices_from_bits(bits, jnp.int32(8)), [0, 1, 7, 0, 7])
    np.testing.assert_array_equal(replay.indices_from_bits(bits, jnp.int32(0)), [0, 0, 0, 0, 0])  # empty: slot 0
    np.testing.assert_array_equal(replay.indices_from_bits(bits, jnp.int32(3)), [0, 1, 1, 2, 0])


def test_indices_drawn_from_bits_cover_the_filled_slots_uniformly():
    bits = jax.vmap(lambda k: replay.index_bits(k, 1000))(jax.random.split(jax.random.key(0), 30))
    indices = np.asarray(replay.indices_from_bits(bits.ravel(), jnp.int32(6)))
    counts = np.bincount(indices, minlength=6)
    assert indices.min() == 0 and indices.max() == 5
    # chi-square with 5 degrees of freedom: 20.5 is its 0.999 quantile
    expected = indices.size / 6
    assert float(((counts - expected) ** 2 / expected).sum()) < 20.5


def test_sample_at_takes_the_given_slots():
    buffer = replay.init(jnp.zeros((2,)), 4)
    buffer = replay.add(buffer, jnp.arange(8.0).reshape(4, 2))
    np.testing.assert_array_equal(replay.sample_at(buffer, jnp.array([3, 0, 3])), [[6, 7], [0, 1], [6, 7]])


# --- n-step windows -----------------------------------------------------------------------


def _two_env_steps(rewards, terminated, done) -> replay.Experience:
    """Vector steps of 2 envs as added by DQN (step-major: slot 2t + env); obs encode the step
    index s (0, 1, ... in add order) as [s], next_obs as [s + 0.5]."""
    rewards = jnp.asarray(rewards, jnp.float32).reshape(-1)
    index = jnp.arange(rewards.shape[0], dtype=jnp.float32)
    return replay.Experience(
        obs=index[:, None],
        action=jnp.arange(rewards.shape[0], dtype=jnp.int32) % 3,
        reward=rewards,
        terminated=jnp.asarray(terminated, bool).reshape(-1),
        next_obs=index[:, None] + 0.5,
        done=jnp.asarray(done, bool).reshape(-1),
    )


def _n_step_rows(buffer, indices, n=3, gamma=0.5):
    batch = jax.jit(replay.n_step_at, static_argnums=(2, 3))(
        buffer, jnp.asarray(indices), n, 2, jnp.float32(gamma))
    return (np.asarray(batch.reward), np.asarray(batch.discount), np.asarray(batch.next_obs[:, 0]),
            np.asarray(batch.obs[:, 0]), np.asarray(batch.action))


def test_n_step_windows_stop_at_episode_ends_and_at_the_newest_step_by_hand():
    """Two envs, 4 vector steps, gamma 0.5, n 3. Env A (even slots): rewards 1, 2, 3, 4, its
    step 1 terminates. Env B (odd slots): 10, 20, 30, 40, its step 2 is truncated."""
    rewards = [[1, 10], [2, 20], [3, 30], [4, 40]]
    terminated = [[0, 0], [1, 0], [0, 0], [0, 0]]
    done = [[0, 0], [1, 0], [0, 1], [0, 0]]
    buffer = replay.add(replay.init(jax.tree.map(lambda x: x[0], _two_env_steps(
        rewards, terminated, done)), 12), _two_env_steps(rewards, terminated, done))
    reward, discount, next_obs, obs, action = _n_step_rows(buffer, [0, 2, 4, 1, 5, 7])
    np.testing.assert_allclose(reward, [
        1 + 0.5 * 2,  # A0: A1 terminates the window after 2 steps
        2,  # A1 terminates itself
        3 + 0.5 * 4,  # A2: A3 is A's newest stored step
        10 + 0.5 * 20 + 0.25 * 30,  # B0: three steps, B2 (truncated) the last
        30,  # B2 is truncated itself
        40,  # B3 is the newest
    ])
    np.testing.assert_allclose(discount, [0.0, 0.0, 0.25, 0.125, 0.5, 0.5])  # 0 after a termination
    np.testing.assert_allclose(next_obs, [2.5, 2.5, 6.5, 5.5, 5.5, 7.5])  # the last step's next obs
    np.testing.assert_allclose(obs, [0, 2, 4, 1, 5, 7])  # the first step's obs and action
    np.testing.assert_array_equal(action, np.array([0, 2, 4, 1, 5, 7]) % 3)


def test_n_step_windows_in_a_wrapped_buffer_never_reach_overwritten_slots_by_hand():
    """Capacity 8, 6 vector steps of 2 envs: steps 4 and 5 overwrote slots 0-3, the write
    position is 4. Env A's rewards are 1..6, no episode ends."""
    rewards = [[t + 1, 0] for t in range(6)]
    zeros = [[0, 0]] * 6
    items = _two_env_steps(rewards, zeros, zeros)
    buffer = replay.init(jax.tree.map(lambda x: x[0], items), 8)
    for step in range(6):  # one vector step per add, as a training loop adds them
        buffer = replay.add(buffer, jax.tree.map(lambda x: x[2 * step:2 * step + 2], items))
    assert int(buffer.position) == 4 and int(buffer.size) == 8
    reward, discount, next_obs, _, _ = _n_step_rows(buffer, [4, 0, 2])
    np.testing.assert_allclose(reward, [
        3 + 0.5 * 4 + 0.25 * 5,  # A's step 2 (slot 4): steps 2, 3, 4, wrapping to slot 0
        5 + 0.5 * 6,  # step 4 (slot 0): steps 4, 5; slot 4 holds the old step 2, not step 6
        6,  # step 5 (slot 2) is A's newest
    ])
    np.testing.assert_allclose(discount, [0.125, 0.25, 0.5])
    np.testing.assert_allclose(next_obs, [8.5, 10.5, 10.5])  # add-order indices of steps 4, 5, 5


def test_experience_keeps_done_only_when_asked():
    transition = rollout.Transition(
        obs=jnp.zeros((3, 1)), action=jnp.zeros(3, jnp.int32), reward=jnp.ones(3),
        terminated=jnp.array([True, False, False]), truncated=jnp.array([False, True, False]),
        next_obs=jnp.ones((3, 1)), extras=(),
    )
    assert replay.experience_from_transition(transition).done is None
    np.testing.assert_array_equal(
        np.asarray(replay.experience_from_transition(transition, keep_done=True).done),
        [True, True, False])
