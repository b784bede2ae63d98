"""Returns-to-go and GAE against numbers computed by hand (termination vs truncation)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np

from rljax.core.returns import discounted_returns, gae

# Two environments, three steps. Env 0 terminates at t=1; env 1 is truncated at t=0.
REWARDS = jnp.array([[1.0, 1.0], [1.0, 2.0], [1.0, 3.0]])
VALUES = jnp.array([[0.5, 1.0], [0.4, 2.0], [0.3, 3.0]])
# V(next observation before auto-reset); env 0's t=1 entry must be ignored (terminated)
NEXT_VALUES = jnp.array([[0.4, 5.0], [9.0, 3.0], [0.2, 4.0]])
TERMINATED = jnp.array([[False, False], [True, False], [False, False]])
TRUNCATED = jnp.array([[False, True], [False, False], [False, False]])


def test_gae_by_hand_with_a_termination_and_a_truncation_in_one_batch():
    advantages, targets = gae(REWARDS, VALUES, NEXT_VALUES, TERMINATED, TRUNCATED, 0.9, 0.8)
    # env 0: deltas 0.86, 0.6, 0.88; A2 = 0.88 (rollout end); A1 = 0.6 (terminated);
    #        A0 = 0.86 + 0.72 * 0.6
    # env 1: deltas 4.5, 2.7, 3.6; A2 = 3.6; A1 = 2.7 + 0.72 * 3.6; A0 = 4.5 (truncated)
    expected = np.array([[1.292, 4.5], [0.6, 5.292], [0.88, 3.6]])
    np.testing.assert_allclose(advantages, expected, rtol=1e-6)
    np.testing.assert_allclose(targets, expected + np.asarray(VALUES), rtol=1e-6)


def test_truncation_bootstraps_from_final_observation():
    _, targets = gae(REWARDS, VALUES, NEXT_VALUES, TERMINATED, TRUNCATED, 0.9, 0.8)
    assert float(targets[0, 1]) == np.float32(1.0 + 0.9 * 5.0)  # r + gamma * V(final obs)
    returns = discounted_returns(REWARDS, TERMINATED, TRUNCATED, NEXT_VALUES, 0.9)
    np.testing.assert_allclose(returns[0, 1], 1.0 + 0.9 * 5.0, rtol=1e-6)


def test_termination_never_bootstraps():
    _, targets = gae(REWARDS, VALUES, NEXT_VALUES, TERMINATED, TRUNCATED, 0.9, 0.8)
    assert float(targets[1, 0]) == 1.0
    both = TRUNCATED.at[1, 0].set(True)  # terminated and truncated on the same step
    _, targets_both = gae(REWARDS, VALUES, NEXT_VALUES, TERMINATED, both, 0.9, 0.8)
    assert float(targets_both[1, 0]) == 1.0


def test_discounted_returns_by_hand():
    returns = discounted_returns(REWARDS, TERMINATED, TRUNCATED, NEXT_VALUES, 0.9)
    # env 0: G2 = 1 + 0.9 * 0.2, G1 = 1, G0 = 1 + 0.9 * 1; env 1: G2 = 3 + 0.9 * 4,
    # G1 = 2 + 0.9 * G2, G0 = 1 + 0.9 * 5 (truncated)
    expected = np.array([[1.9, 5.5], [1.0, 2 + 0.9 * 6.6], [1.18, 6.6]])
    np.testing.assert_allclose(returns, expected, rtol=1e-6)


def test_monte_carlo_returns_with_zero_bootstrap():
    returns = discounted_returns(REWARDS, TERMINATED, TRUNCATED, jnp.zeros_like(REWARDS), 0.9)
    expected = np.array([[1.9, 1.0], [1.0, 2 + 0.9 * 3], [1.0, 3.0]])
    np.testing.assert_allclose(returns, expected, rtol=1e-6)


def test_gamma_one_lambda_one_gae_is_monte_carlo_minus_value():
    rewards = jnp.ones((4, 1))
    values = jnp.array([[0.1], [0.2], [0.3], [0.4]])
    flags = jnp.zeros((4, 1), bool)
    next_values = jnp.concatenate([values[1:], jnp.zeros((1, 1))])
    advantages, targets = gae(rewards, values, next_values, flags.at[3].set(True), flags, 1.0, 1.0)
    np.testing.assert_allclose(targets[:, 0], [4, 3, 2, 1], rtol=1e-6)
    np.testing.assert_allclose(advantages, targets - values, rtol=1e-6)


def test_returns_are_jittable_and_keep_shapes():
    advantages, targets = jax.jit(gae)(REWARDS, VALUES, NEXT_VALUES, TERMINATED, TRUNCATED, 0.99, 0.95)
    chex.assert_shape([advantages, targets], (3, 2))
    returns = jax.jit(discounted_returns)(REWARDS, TERMINATED, TRUNCATED, NEXT_VALUES, 0.99)
    chex.assert_shape(returns, (3, 2))


def test_discounted_returns_keep_the_rewards_dtype_when_values_differ():
    # float16 rewards with float32 values: G1 = 2 + 0.5 * 0.25 = 2.125, G0 = 1 + 0.5 * G1 = 2.0625
    # (both exact in float16); the scan's carry stays in the rewards' dtype.
    rewards = jnp.array([[1.0], [2.0]], jnp.float16)
    next_values = jnp.array([[0.5], [0.25]], jnp.float32)
    flags = jnp.zeros((2, 1), bool)
    returns = discounted_returns(rewards, flags, flags, next_values, 0.5)
    assert returns.dtype == jnp.float16
    np.testing.assert_array_equal(np.asarray(returns, np.float32), [[2.0625], [2.125]])
