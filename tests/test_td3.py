"""TD3's own parts: the clipped double-Q target with target policy smoothing on a two-transition
batch (one termination, one time-limit truncation) against numpy forward passes, the actor's
deterministic policy gradient loss, and the delayed updates counted over whole runs."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rljax.algos import td3
from rljax.core import off_policy
from test_sac import RELU, numpy_critics, two_transitions
from tiny import numpy_mlp, raw

CONFIG = td3.Config(total_timesteps=48, num_envs=2, buffer_size=64, batch_size=2, learning_starts=8,
                    train_frequency=2, actor_hidden=(5,), critic_hidden=(6,), gamma=0.9,
                    policy_noise=0.4, noise_clip=0.3)


@pytest.fixture(scope="module")
def setup():
    state = td3.init(jax.random.key(0), CONFIG)
    targets = jax.tree.map(lambda x: 0.5 * x + 0.1, state.target_params)
    learner = off_policy.Learner(state.params, targets, state.opt_state, jnp.array(False))
    return learner, td3.make_parts(CONFIG), jnp.array([[[0.3], [-1.1]]])  # smoothing [1, B, d]


def test_clipped_double_q_target_bootstraps_at_the_truncation_not_at_the_termination(setup):
    """a~' = clip(mu'(s') + clip(0.4 eps, -0.3, 0.3), -1, 1) with the target actor; y_0 = r_0,
    y_1 = r_1 + 0.9 min_i Q'_i(s'_1, a~'_1); loss sum_i mean_b (Q_i - y)^2, all in numpy."""
    learner, parts, normals = setup
    batch = two_transitions()
    mu = np.tanh(numpy_mlp(learner.target_params["actor"]["params"]["MLP_0"], batch.next_obs, RELU))
    smoothed = np.clip(mu + np.clip(0.4 * np.asarray(normals[0]), -0.3, 0.3), -1, 1)
    assert np.any(np.abs(0.4 * np.asarray(normals[0])) > 0.3)  # the clip matters for one row
    next_q = numpy_critics(learner.target_params["critic"], batch.next_obs, smoothed)
    target = np.array([-1.5, -0.75 + 0.9 * next_q.min(axis=0)[1]])
    q = numpy_critics(learner.params["critic"], batch.obs, batch.action)

    np.testing.assert_allclose(
        np.asarray(td3.critic_target(batch.reward, batch.terminated, jnp.asarray(next_q, jnp.float32), 0.9)),
        target, rtol=1e-5)
    np.testing.assert_allclose(
        np.asarray(td3.smoothed_target_action(jnp.asarray(mu, jnp.float32), normals[0], 0.4, 0.3)),
        smoothed, rtol=1e-5)
    _, metrics = td3.update(learner, batch, normals, False, CONFIG, parts)
    np.testing.assert_allclose(float(metrics["critic_loss"]), np.sum(np.mean((q - target) ** 2, -1)), rtol=1e-4)


def test_actor_loss_is_minus_the_first_critic_at_the_actors_action(setup):
    learner, parts, _ = setup
    obs = two_transitions().obs
    action = np.tanh(numpy_mlp(learner.params["actor"]["params"]["MLP_0"], obs, RELU))
    q_first = numpy_critics(learner.params["critic"], obs, action)[0]
    loss, _ = td3.actor_loss(learner.params["actor"], learner.params["critic"], obs, parts)
    np.testing.assert_allclose(float(loss), -q_first.mean(), rtol=1e-4)


def test_a_critic_only_step_leaves_the_actor_and_both_targets_alone(setup):
    learner, parts, normals = setup
    critic_only, _ = td3.update(learner, two_transitions(), normals, False, CONFIG, parts)
    both, _ = td3.update(learner, two_transitions(), normals, True, CONFIG, parts)
    same = lambda a, b: all(jax.tree.leaves(jax.tree.map(np.array_equal, raw(a), raw(b))))  # noqa: E731
    assert same(critic_only.params["actor"], learner.params["actor"])
    assert same(critic_only.target_params, learner.target_params)
    assert not same(critic_only.params["critic"], learner.params["critic"])
    assert not same(both.params["actor"], learner.params["actor"])
    for name in ("actor", "critic"):
        assert not same(both.target_params[name], learner.target_params[name])


@pytest.mark.parametrize("gradient_steps, policy_delay, rounds", [(1, 2, 2), (3, 2, 2), (2, 3, 3)])
def test_the_actor_is_updated_on_every_policy_delay_th_gradient_step(gradient_steps, policy_delay, rounds):
    """Counted by the Adam states over a whole run of 48 env steps in rounds of 2: 24 rounds,
    rounds 4..23 after learning_starts, so 20 x gradient_steps critic steps; the actor steps are
    the gradient-step slots r G + j + 1 (round r, step j) divisible by policy_delay. An iteration
    is `rounds` rounds (whole delay periods)."""
    config = td3.Config(**{**{f: getattr(CONFIG, f) for f in ("num_envs", "buffer_size", "batch_size",
                                                            "actor_hidden", "critic_hidden")},
                           "total_timesteps": 48, "learning_starts": 8, "train_frequency": 2,
                           "gradient_steps": gradient_steps, "policy_delay": policy_delay})
    assert config.rounds == rounds
    state, _ = jax.jit(td3.train)(jax.random.key(2), config)
    critic_steps = 20 * gradient_steps
    assert int(state.gradient_steps) == critic_steps
    assert int(jax.tree.leaves(state.opt_state["critic"])[0]) == critic_steps
    actor_steps = sum((r * gradient_steps + j + 1) % policy_delay == 0
                      for r in range(4, 24) for j in range(gradient_steps))
    assert int(jax.tree.leaves(state.opt_state["actor"])[0]) == actor_steps
