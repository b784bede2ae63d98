"""PPO's Config fields that no other test pins down, each against a number worked out here: the
rollout's and the run's sizes, the Adam step count of an update, the learning-rate schedule, the
step size and Adam's epsilon, the torso sizes and activation, and GAE's lambda (issue 34)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import probe_envs  # noqa: F401  (registers the Probe-* environments)
from rljax.algos import ppo
from tiny import numpy_mlp


def small(**fields) -> ppo.Config:
    base = dict(env_id="Probe-ConstantReward-v0", num_envs=2, num_steps=4, num_minibatches=1,
                update_epochs=1, total_timesteps=8, actor_hidden=(4,), critic_hidden=(4,))
    return ppo.Config(**{**base, **fields})


def test_num_envs_num_steps_and_total_timesteps_size_the_rollout_and_the_run():
    """Probe-ConstantReward ends an episode at every step: 3 envs x 5 steps = 15 episodes and 15
    env steps per iteration, and 37 timesteps round down to 2 iterations."""
    config = small(num_envs=3, num_steps=5, num_minibatches=3, total_timesteps=37)
    state, metrics = jax.jit(ppo.train, static_argnums=1)(jax.random.key(0), config)
    assert metrics["env_steps"].shape == (2,)
    np.testing.assert_array_equal(metrics["env_steps"], [15, 30])
    np.testing.assert_array_equal(metrics["episodes_completed"], [15, 15])
    assert metrics["episodes_completed"].dtype == jnp.int32  # a count, written as one
    assert state.runner.obs.shape == (3, 1)
    parts = ppo.make_parts(config)
    _, transitions, _, advantages, _ = ppo.collect(state.rng, state.params, state.runner, config, parts)
    assert transitions.reward.shape == advantages.shape == (5, 3)


@pytest.mark.parametrize("update_epochs, num_minibatches", [(1, 1), (3, 2)])
def test_an_iteration_takes_update_epochs_times_num_minibatches_adam_steps(update_epochs, num_minibatches):
    config = small(update_epochs=update_epochs, num_minibatches=num_minibatches)
    state = ppo.init(jax.random.key(0), config)
    parts = ppo.make_parts(config)
    state, _ = jax.jit(lambda s: ppo.iterate(s, config, parts))(state)
    adam_state = state.opt_state[1]
    assert int(adam_state.count) == update_epochs * num_minibatches


@pytest.mark.parametrize("anneal_lr", [True, False])
def test_the_learning_rate_is_annealed_linearly_to_zero_only_with_anneal_lr(anneal_lr):
    config = small(learning_rate=3e-3, anneal_lr=anneal_lr, total_timesteps=4 * 8)
    _, metrics = jax.jit(ppo.train, static_argnums=1)(jax.random.key(0), config)
    expected = [3e-3, 2.25e-3, 1.5e-3, 0.75e-3] if anneal_lr else [3e-3] * 4
    np.testing.assert_allclose(metrics["learning_rate"], expected, rtol=1e-6)


def test_one_update_moves_each_parameter_by_minus_lr_times_adams_first_step():
    """With one epoch of one minibatch, the update is one Adam step on the whole batch: its first
    bias-corrected step is g / (|g| + adam_eps) (m_hat = g, v_hat = g^2), and the parameters move
    by -learning_rate times that. g is the gradient of the loss on the batch collected with the
    same key (the minibatch is a permutation of it, and the loss is a mean, so its order is moot)."""
    lr, eps = 2e-3, 1e-3
    config = small(learning_rate=lr, adam_eps=eps, anneal_lr=False, max_grad_norm=1e6)
    parts = ppo.make_parts(config)

    @jax.jit
    def update_and_gradient():
        state = ppo.init(jax.random.key(0), config)
        new_state, _ = ppo.iterate(state, config, parts)
        _, rollout_key, _ = jax.random.split(state.rng, 3)
        _, transitions, _, advantages, targets = ppo.collect(rollout_key, state.params, state.runner, config, parts)
        batch = ppo.flatten_batch(transitions, advantages, targets)
        grads = jax.grad(lambda p: ppo.ppo_loss(p, batch, state.kl_beta, config, parts.network, parts.head)[0])(
            state.params)
        return state, new_state, grads

    state, new_state, grads = update_and_gradient()
    for old, new, g in zip(jax.tree.leaves(state.params), jax.tree.leaves(new_state.params),
                           jax.tree.leaves(grads)):
        g = np.asarray(g, np.float64)
        expected = -lr * g / (np.abs(g) + eps)
        np.testing.assert_allclose(np.asarray(new) - np.asarray(old), expected, rtol=2e-3, atol=2e-8)
    moved = np.concatenate([np.ravel(np.asarray(n) - np.asarray(o)) for o, n in
                            zip(jax.tree.leaves(state.params), jax.tree.leaves(new_state.params))])
    assert np.abs(moved).max() > 0.5 * lr  # some entry's gradient is well above eps


@pytest.mark.parametrize("adam_eps", [1e-5, 1e-3])
def test_adam_eps_is_the_denominators_epsilon_of_the_first_step(adam_eps):
    """A gradient of 1e-5 everywhere: Adam's first direction is 1e-5 / (1e-5 + adam_eps),
    0.5 at 1e-5 and 1/101 at 1e-3."""
    config = small(adam_eps=adam_eps, max_grad_norm=1e6)
    params = {"w": jnp.zeros(3)}
    optimizer = ppo.make_parts(config).optimizer
    updates, _ = optimizer.update({"w": jnp.full(3, 1e-5)}, optimizer.init(params), params)
    np.testing.assert_allclose(updates["w"], 1e-5 / (1e-5 + adam_eps), rtol=1e-4)


def test_actor_hidden_and_critic_hidden_give_the_torsos_layer_sizes():
    """CartPole: 4 observations, 2 actions."""
    config = ppo.Config(num_envs=2, num_steps=4, num_minibatches=1, total_timesteps=8,
                        actor_hidden=(3, 5), critic_hidden=(7,))
    params = ppo.init(jax.random.key(0), config).params["params"]
    shapes = jax.tree.map(np.shape, params)
    assert shapes == {
        "actor": {"Dense_0": {"kernel": (4, 3), "bias": (3,)}, "Dense_1": {"kernel": (3, 5), "bias": (5,)},
                  "Dense_2": {"kernel": (5, 2), "bias": (2,)}},
        "critic": {"Dense_0": {"kernel": (4, 7), "bias": (7,)}, "Dense_1": {"kernel": (7, 1), "bias": (1,)}},
    }


NUMPY_ACTIVATIONS = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0)}


@pytest.mark.parametrize("activation", ["tanh", "relu"])
def test_activation_is_the_nonlinearity_between_the_torsos_layers(activation):
    config = ppo.Config(num_envs=2, num_steps=4, num_minibatches=1, total_timesteps=8,
                        actor_hidden=(6, 5), critic_hidden=(6,), activation=activation)
    params = ppo.init(jax.random.key(1), config).params
    obs = np.array([[0.5, -1.0, 2.0, -0.3], [-2.0, 1.5, 0.1, 0.7]], np.float32)
    logits, value = ppo.make_parts(config).network.apply(params, jnp.asarray(obs))
    act = NUMPY_ACTIVATIONS[activation]
    np.testing.assert_allclose(logits, numpy_mlp(params["params"]["actor"], obs, act), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(value, numpy_mlp(params["params"]["critic"], obs, act)[:, 0], rtol=1e-4, atol=1e-6)
    other = NUMPY_ACTIVATIONS["relu" if activation == "tanh" else "tanh"]
    assert not np.allclose(value, numpy_mlp(params["params"]["critic"], obs, other)[:, 0], rtol=1e-3)


def numpy_gae(reward, value, next_value, terminated, truncated, gamma, lam):
    """GAE by its recursion, float64 [T, N]: delta_t = r_t + gamma (1 - term_t) V(s'_t) - V(s_t),
    A_t = delta_t + gamma lam (1 - done_t) A_{t+1}; a truncation bootstraps but cuts the trace."""
    reward, value, next_value = (np.asarray(x, np.float64) for x in (reward, value, next_value))
    terminated, truncated = np.asarray(terminated), np.asarray(truncated)
    advantage = np.zeros_like(reward)
    running = np.zeros(reward.shape[1])
    for t in reversed(range(reward.shape[0])):
        delta = reward[t] + gamma * (1 - terminated[t]) * next_value[t] - value[t]
        running = delta + gamma * lam * (1 - (terminated[t] | truncated[t])) * running
        advantage[t] = running
    return advantage


@pytest.mark.parametrize("gamma, gae_lambda", [(0.8, 0.5), (0.95, 0.0), (0.7, 1.0)])
def test_collect_uses_the_configs_gamma_and_gae_lambda(gamma, gae_lambda):
    """Probe-TimeLimit (reward 1, truncated every 3 steps) over 8 steps: the advantages are
    GAE's recursion written above at the config's gamma and lambda, with V from the critic."""
    config = small(env_id="Probe-TimeLimit-v0", num_envs=1, num_steps=8, gamma=gamma,
                   gae_lambda=gae_lambda)
    state = ppo.init(jax.random.key(0), config)
    parts = ppo.make_parts(config)
    _, transitions, _, advantages, targets = ppo.collect(state.rng, state.params, state.runner, config, parts)
    value_of = lambda obs: np.asarray(parts.network.apply(state.params, obs, method=ppo.ActorCritic.value))
    values, next_values = value_of(transitions.obs), value_of(transitions.next_obs)
    expected = numpy_gae(transitions.reward, values, next_values, transitions.terminated,
                         transitions.truncated, gamma, gae_lambda)
    np.testing.assert_allclose(advantages, expected, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(targets, expected + values, rtol=1e-4, atol=1e-6)
    default = numpy_gae(transitions.reward, values, next_values, transitions.terminated,
                        transitions.truncated, 0.99, 0.95)
    assert not np.allclose(expected, default, rtol=1e-3)  # the defaults would give other numbers


def test_the_state_carries_beta_and_the_last_episodes_statistics_into_the_next_iteration():
    """kl_penalty with a KL target far above any KL: beta halves at every iteration, from the
    beta the state carries: 0.8 -> 0.4, 0.2, 0.1. Probe-TimeLimit (3-step episodes of reward 1)
    in rounds of 2 steps: episodes end in iterations 2 and 3, none in 1 and 4, which report the
    last statistics the state holds (0 before any episode ended)."""
    config = small(objective="kl_penalty", kl_target=1e3, kl_beta_init=0.8, total_timesteps=24)
    _, metrics = jax.jit(ppo.train, static_argnums=1)(jax.random.key(0), config)
    np.testing.assert_allclose(metrics["kl_beta"], [0.4, 0.2, 0.1], rtol=1e-6)
    config = small(env_id="Probe-TimeLimit-v0", num_envs=1, num_steps=2, total_timesteps=8,
                   num_minibatches=1)
    _, metrics = jax.jit(ppo.train, static_argnums=1)(jax.random.key(0), config)
    np.testing.assert_array_equal(metrics["episodes_completed"], [0, 1, 1, 0])
    np.testing.assert_allclose(metrics["episode_return"], [0.0, 3.0, 3.0, 3.0])
    np.testing.assert_allclose(metrics["episode_length"], [0.0, 3.0, 3.0, 3.0])
