"""SAC's own parts: the soft critic target and loss on a two-transition batch (one termination,
one time-limit truncation) against numpy forward passes of the networks, the temperature loss's
gradient sign and its step on alpha, and the actor's loss against the same numpy formulas."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rljax.algos import sac
from rljax.core import off_policy, replay
from rljax.core.rollout import Transition
from tiny import numpy_mlp

RELU = lambda x: np.maximum(x, 0.0)  # noqa: E731
CONFIG = sac.Config(total_timesteps=48, num_envs=2, buffer_size=64, batch_size=2, learning_starts=8,
                    train_frequency=2, actor_hidden=(5,), critic_hidden=(6,), gamma=0.9,
                    temperature=0.3)


def two_transitions() -> replay.Experience:
    """Pendulum-shaped: transition 0 ends in a termination, transition 1 in a time-limit cut
    (terminated False; next_obs is the final observation, which it must bootstrap from)."""
    transition = Transition(
        obs=jnp.array([[0.6, 0.8, -1.0], [-0.28, 0.96, 2.0]]),
        action=jnp.array([[0.25], [-0.5]]),
        reward=jnp.array([-1.5, -0.75]),
        terminated=jnp.array([True, False]),
        truncated=jnp.array([False, True]),
        next_obs=jnp.array([[0.0, 1.0, 0.5], [0.8, -0.6, -3.0]]),
        extras=None,
    )
    return replay.experience_from_transition(transition)


def numpy_squashed(actor_layers, obs, noise):
    """(a, log pi(a)) of the actor in float64 numpy, log pi by the textbook formula
    log N(u) - sum log(1 - tanh(u)^2)."""
    out = numpy_mlp(actor_layers, obs, RELU)
    mean, log_std = out[:, :1], np.clip(out[:, 1:], -20, 2)
    u = mean + np.exp(log_std) * noise
    log_normal = -0.5 * noise ** 2 - log_std - 0.5 * math.log(2 * math.pi)
    return np.tanh(u), np.sum(log_normal - np.log(1 - np.tanh(u) ** 2), axis=-1)


def numpy_critics(critic_params, obs, action):
    """Both critics' Q float64[2, B] in numpy."""
    inputs = np.concatenate([np.asarray(obs, np.float64), np.asarray(action, np.float64)], -1)
    return np.stack([numpy_mlp(jax.tree.map(lambda x: x[i], critic_params)["params"]["MLP_0"], inputs,
                               RELU)[:, 0] for i in range(2)])


def jitted_update(config, parts, module=sac):
    """`module.update` (SAC's or TD3's) with the actor's step, as one program (op by op it
    compiles one per operation)."""
    return jax.jit(lambda learner, batch, normals: module.update(learner, batch, normals, True, config, parts))


@pytest.fixture(scope="module")
def setup():
    state = jax.jit(sac.init, static_argnums=1)(jax.random.key(0), CONFIG)
    parts = sac.make_parts(CONFIG)
    # targets unlike the online critics, so a mix-up of the two shows
    targets = {"critic": jax.tree.map(lambda x: 0.5 * x + 0.1, state.params["critic"])}
    learner = off_policy.Learner(state.params, targets, state.opt_state, jnp.array(False))
    normals = jnp.array([[[0.3], [-1.1]], [[0.7], [0.2]]])  # [2 draws, B, d]
    return learner, parts, normals


def test_soft_target_bootstraps_at_the_truncation_not_at_the_termination(setup):
    """y_0 = r_0; y_1 = r_1 + gamma (min_i Q'_i(s'_1, a'_1) - alpha log pi(a'_1 | s'_1)), with
    alpha = 0.3, gamma = 0.9, everything in numpy; the critic loss is
    0.5 sum_i mean_b (Q_i(s_b, a_b) - y_b)^2."""
    learner, parts, normals = setup
    batch = two_transitions()
    assert batch.terminated.tolist() == [True, False]
    actor_layers = learner.params["actor"]["params"]["MLP_0"]
    next_action, next_log_prob = numpy_squashed(actor_layers, batch.next_obs, np.asarray(normals[0]))
    next_q = numpy_critics(learner.target_params["critic"], batch.next_obs, next_action)
    soft = next_q.min(axis=0) - 0.3 * next_log_prob
    target = np.array([-1.5, -0.75 + 0.9 * soft[1]])
    q = numpy_critics(learner.params["critic"], batch.obs, batch.action)
    expected_loss = 0.5 * np.sum(np.mean((q - target) ** 2, axis=-1))

    np.testing.assert_allclose(
        np.asarray(sac.critic_target(batch.reward, batch.terminated, jnp.asarray(next_q, jnp.float32),
                                     jnp.asarray(next_log_prob, jnp.float32), 0.9, 0.3)),
        target, rtol=1e-5)
    _, metrics = jitted_update(CONFIG, parts)(learner, batch, normals)
    np.testing.assert_allclose(float(metrics["critic_loss"]), expected_loss, rtol=1e-4)
    np.testing.assert_allclose(float(metrics["q_mean"]), q.mean(), rtol=1e-4, atol=1e-6)


def test_actor_loss_is_alpha_log_pi_minus_the_smaller_critic(setup):
    learner, parts, normals = setup
    batch = two_transitions()
    actor_layers = learner.params["actor"]["params"]["MLP_0"]
    action, log_prob = numpy_squashed(actor_layers, batch.obs, np.asarray(normals[1]))
    q = numpy_critics(learner.params["critic"], batch.obs, action).min(axis=0)
    loss, _ = sac.actor_loss(learner.params["actor"], learner.params["critic"], batch.obs,
                             normals[1], 0.3, parts)
    np.testing.assert_allclose(float(loss), np.mean(0.3 * log_prob - q), rtol=1e-4)


@pytest.mark.parametrize("log_prob, sign", [(2.0, -1.0), (-3.0, 1.0)])
def test_temperature_gradient_raises_alpha_below_the_target_entropy_and_lowers_it_above(log_prob, sign):
    """Target entropy -1: entropy -log pi = -2 is below it (alpha must rise: the loss's gradient
    in log alpha is -(log pi + target) = -1 < 0), 3 is above (gradient +2 > 0)."""
    grad = jax.grad(lambda la: sac.temperature_loss(la, jnp.full((4,), log_prob), -1.0)[0])(jnp.array(0.2))
    np.testing.assert_allclose(float(grad), -(log_prob - 1.0))
    assert np.sign(float(grad)) == sign


def test_a_gradient_step_moves_log_alpha_by_adams_first_step_against_that_gradient(setup):
    """Adam's first step is -lr sign(g): log alpha moves by +lr when the policy's entropy is
    below -|A| (here: a near-deterministic actor, whose log pi is large)."""
    learner, parts, normals = setup
    sharp = jax.tree.map(lambda x: x, learner.params)
    bias = sharp["actor"]["params"]["MLP_0"]["Dense_1"]["bias"]
    sharp["actor"]["params"]["MLP_0"]["Dense_1"]["bias"] = bias.at[1].set(-8.0)  # std e^-8
    sharp["actor"]["params"]["MLP_0"]["Dense_1"]["kernel"] = 0.0 * sharp["actor"]["params"]["MLP_0"]["Dense_1"]["kernel"]
    before = float(learner.params["log_alpha"])
    after, _ = jitted_update(CONFIG, parts)(learner._replace(params=sharp), two_transitions(), normals)
    np.testing.assert_allclose(float(after.params["log_alpha"]) - before, CONFIG.learning_rate, rtol=1e-3)
    fixed = sac.Config(**{**{f: getattr(CONFIG, f) for f in ("total_timesteps", "num_envs", "buffer_size",
                                                           "batch_size", "learning_starts", "train_frequency",
                                                           "actor_hidden", "critic_hidden")},
                          "learn_temperature": False})
    kept, metrics = jitted_update(fixed, parts)(learner._replace(params=sharp), two_transitions(), normals)
    assert float(kept.params["log_alpha"]) == before and float(metrics["temperature"]) == 1.0
