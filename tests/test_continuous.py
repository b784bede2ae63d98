"""Continuous actions and every gymnax env that fits: the Gaussian head against closed forms,
the Box-bounds rule (the env gets the clipped action, the log-prob is of the unclipped sample),
a continuous probe PPO must solve, the refusals of spaces an algorithm cannot handle, and
MinAtar's image observations flattened for the MLPs."""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.stats
from gymnax.environments import spaces

import probe_envs  # noqa: F401  (registers the Probe-* environments)
from probe_envs import ProbeEnv
from rljax.core import policies
from rljax.algos import dqn, ppo, q_learning, reinforce
from rljax.envs import register
from rljax.core.networks import ActorCritic, flatten_observations


# ---------------------------------------------------------------------------------------------
# The Gaussian head against closed forms computed independently
# ---------------------------------------------------------------------------------------------

GAUSSIAN = policies.Gaussian(3, (-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))


def _random_gaussian(seed: int, shape=(5, 3)):
    rng = np.random.default_rng(seed)
    mean = rng.normal(size=shape).astype(np.float32)
    log_std = rng.uniform(-1.5, 1.0, size=shape).astype(np.float32)
    return mean, log_std, rng


def test_gaussian_log_prob_and_entropy_match_scipy_norm():
    mean, log_std, rng = _random_gaussian(0)
    action = (mean + rng.normal(size=mean.shape) * 2.0).astype(np.float32)
    dist = policies.GaussianParams(jnp.asarray(mean), jnp.asarray(log_std))
    expected_log_prob = scipy.stats.norm.logpdf(action, mean, np.exp(log_std)).sum(axis=-1)
    expected_entropy = scipy.stats.norm.entropy(mean, np.exp(log_std)).sum(axis=-1)
    np.testing.assert_allclose(GAUSSIAN.log_prob(dist, jnp.asarray(action)), expected_log_prob, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(GAUSSIAN.entropy(dist), expected_entropy, rtol=1e-5, atol=1e-5)


def test_gaussian_kl_matches_numerical_integration():
    mean_p, log_std_p, _ = _random_gaussian(1, (2, 3))
    mean_q, log_std_q, _ = _random_gaussian(2, (2, 3))
    expected = np.zeros(2)
    for row in range(2):
        for i in range(3):  # a diagonal Gaussian's KL is the sum of the 1-D ones
            p = scipy.stats.norm(mean_p[row, i], np.exp(log_std_p[row, i]))
            q = scipy.stats.norm(mean_q[row, i], np.exp(log_std_q[row, i]))
            integrand = lambda x: p.pdf(x) * (p.logpdf(x) - q.logpdf(x))  # noqa: E731
            expected[row] += scipy.integrate.quad(integrand, -30, 30, limit=200)[0]
    old = policies.GaussianParams(jnp.asarray(mean_p), jnp.asarray(log_std_p))
    new = policies.GaussianParams(jnp.asarray(mean_q), jnp.asarray(log_std_q))
    np.testing.assert_allclose(GAUSSIAN.kl(old, new), expected, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(GAUSSIAN.kl(old, old), np.zeros(2), atol=1e-6)


def test_gaussian_samples_have_the_mean_and_std_of_the_distribution():
    dist = policies.GaussianParams(
        jnp.broadcast_to(jnp.array([0.5, -2.0, 0.0]), (20_000, 3)),
        jnp.broadcast_to(jnp.log(jnp.array([0.1, 1.0, 3.0])), (20_000, 3)),
    )
    samples = np.asarray(GAUSSIAN.sample(jax.random.key(0), dist))
    np.testing.assert_allclose(samples.mean(axis=0), [0.5, -2.0, 0.0], atol=0.05)
    np.testing.assert_allclose(samples.std(axis=0), [0.1, 1.0, 3.0], rtol=0.03)
    # sampling is unbounded; the bounds are applied by to_env / act only
    assert np.abs(samples).max() > 1.0
    greedy = GAUSSIAN.act(jax.random.key(1), dist, greedy=True)
    np.testing.assert_array_equal(greedy[0], np.array([0.5, -1.0, 0.0], np.float32))


def test_head_for_picks_the_head_from_the_action_space():
    assert policies.head_for(spaces.Discrete(3)) == policies.Categorical(3)
    box = spaces.Box(jnp.array([-2.0, 0.0]), jnp.array([2.0, 1.0]), (2,), jnp.float32)
    assert policies.head_for(box) == policies.Gaussian(2, (-2.0, 0.0), (2.0, 1.0))
    with pytest.raises(ValueError, match=r"no policy head for the action space Dict\(keys=\['a'\]\)"):
        policies.head_for(spaces.Dict({"a": spaces.Discrete(2)}))


def test_gaussian_log_std_is_one_learned_vector_independent_of_the_state():
    network = ActorCritic(num_actions=2, actor_hidden=(8,), critic_hidden=(8,), log_std_init=0.0)
    params = network.init(jax.random.key(0), jnp.zeros((3,)))
    chex.assert_shape(params["params"]["log_std"], (2,))
    np.testing.assert_array_equal(params["params"]["log_std"], np.zeros(2))
    params["params"]["log_std"] = jnp.array([-1.0, 0.5])
    obs = jax.random.normal(jax.random.key(1), (4, 3))
    dist, _ = network.apply(params, obs)
    chex.assert_shape((dist.mean, dist.log_std), (4, 2))
    np.testing.assert_array_equal(dist.log_std, np.tile([-1.0, 0.5], (4, 1)))
    assert not np.allclose(dist.mean[0], dist.mean[1])  # the mean depends on the state


# ---------------------------------------------------------------------------------------------
# The Box-bounds rule, in training, act and evaluate
# ---------------------------------------------------------------------------------------------

PROBE = "Probe-ContinuousTarget-v0"  # Box [-1, 1], reward -(a - 0.7)^2, echoes the action


def _mean_far_above_the_bound(params, path):
    """Set the actor's output bias to 5 and its log-std to log 0.5: with the probe's zero
    observation the actor's output is exactly its bias, so every sample is far above 1."""
    params = jax.tree.map(lambda x: x, params)
    node = params["params"]
    for key in path:
        node = node[key]
    node["bias"] = jnp.full_like(node["bias"], 5.0)
    params["params"]["log_std"] = jnp.full_like(params["params"]["log_std"], math.log(0.5))
    return params


def test_ppo_env_receives_the_clipped_action_and_the_log_prob_is_of_the_unclipped_sample():
    config = ppo.Config(env_id=PROBE, num_envs=4, num_steps=8, total_timesteps=32, num_minibatches=1)
    state = ppo.init(jax.random.key(0), config)
    params = _mean_far_above_the_bound(state.params, ("actor", "Dense_2"))
    parts = ppo.make_parts(config)
    _, transitions, _, _, _ = ppo.collect(jax.random.key(1), params, state.runner, config, parts)
    sampled = np.asarray(transitions.action)
    chex.assert_shape(sampled, (8, 4, 1))
    assert sampled.dtype == np.float32 and sampled.min() > 1.0  # stored unclipped
    np.testing.assert_array_equal(transitions.next_obs, np.ones((8, 4, 1)))  # env got 1.0
    np.testing.assert_allclose(transitions.reward, np.full((8, 4), -0.09), rtol=1e-6)
    expected = scipy.stats.norm.logpdf(sampled[..., 0], 5.0, 0.5)
    np.testing.assert_allclose(transitions.extras["log_prob"], expected, rtol=1e-5)
    # greedy = the clipped mean, in act and evaluate alike
    state = state.replace(params=params)
    np.testing.assert_array_equal(ppo.act(config, state, jnp.zeros((2, 1)), jax.random.key(2)), np.ones((2, 1)))
    returns = ppo.evaluate(jax.random.key(3), config, state, num_episodes=3)
    np.testing.assert_allclose(returns, np.full(3, -0.09), rtol=1e-6)
    sampled_actions = ppo.act(config, state, jnp.zeros((5, 1)), jax.random.key(4), greedy=False)
    np.testing.assert_array_equal(sampled_actions, np.ones((5, 1)))  # sampled, then clipped


def test_reinforce_follows_the_same_bounds_rule():
    config = reinforce.Config(env_id=PROBE, num_envs=4, total_timesteps=12, policy_hidden=(8,), value_hidden=(8,))
    state = reinforce.init(jax.random.key(0), config)
    policy = _mean_far_above_the_bound({"params": state.params["policy"]["params"]}, ("MLP_0", "Dense_1"))
    env, env_params = ppo.make(PROBE)
    batch = reinforce.collect_episodes(jax.random.key(1), config, policy, env, env_params)
    first = np.asarray(batch.action[0])
    chex.assert_shape(first, (4, 1))
    assert first.min() > 1.0
    np.testing.assert_allclose(batch.reward[0], np.full(4, -0.09), rtol=1e-6)
    state = state.replace(params={**state.params, "policy": policy})
    np.testing.assert_array_equal(reinforce.act(config, state, jnp.zeros((2, 1)), jax.random.key(2)), np.ones((2, 1)))
    np.testing.assert_allclose(reinforce.evaluate(jax.random.key(3), config, state, num_episodes=2), [-0.09, -0.09], rtol=1e-6)


@pytest.mark.timeout(120)
def test_ppo_solves_the_continuous_target_probe():
    config = ppo.Config(
        env_id=PROBE,
        num_envs=8,
        num_steps=8,
        total_timesteps=64 * 60,
        num_minibatches=4,
        learning_rate=1e-2,
        ent_coef=0.0,
        actor_hidden=(16,),
        critic_hidden=(16,),
    )
    state, metrics = jax.jit(ppo.train)(jax.random.key(0), config)
    greedy = ppo.act(config, state, jnp.zeros((1, 1)), jax.random.key(1))
    assert abs(float(greedy[0, 0]) - 0.7) < 1e-2, float(greedy[0, 0])
    assert float(metrics["episode_return"][-1]) > -0.05


# ---------------------------------------------------------------------------------------------
# Pendulum-v1 (gymnax's, through rljax.make): float actions, finite metrics
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("objective", ["clip", "kl_penalty"])
def test_ppo_trains_on_pendulum_with_float_actions_and_finite_metrics(objective):
    config = ppo.Config(
        env_id="Pendulum-v1", num_envs=2, num_steps=16, total_timesteps=64, num_minibatches=2,
        update_epochs=1, actor_hidden=(16,), critic_hidden=(16,), objective=objective,
    )
    state, metrics = jax.jit(ppo.train)(jax.random.key(0), config)
    for name, values in metrics.items():
        chex.assert_shape(values, (2,))
        assert np.all(np.isfinite(np.asarray(values, float))), name
    assert not np.any(metrics["diverged"])
    parts = ppo.make_parts(config)
    _, transitions, _, _, _ = ppo.collect(state.rng, state.params, state.runner, config, parts)
    chex.assert_shape(transitions.action, (16, 2, 1))
    assert jnp.issubdtype(transitions.action.dtype, jnp.floating)
    actions = ppo.act(config, state, transitions.obs[0], jax.random.key(1), greedy=False)
    chex.assert_shape(actions, (2, 1))
    assert np.all(np.abs(np.asarray(actions)) <= 2.0)


def test_reinforce_trains_on_pendulum_with_finite_metrics():
    config = reinforce.Config(env_id="Pendulum-v1", num_envs=2, total_timesteps=2 * 200 * 2, policy_hidden=(8,), value_hidden=(8,))
    state, metrics = jax.jit(reinforce.train)(jax.random.key(0), config)
    for name, values in metrics.items():
        assert np.all(np.isfinite(np.asarray(values, float))), name
    assert np.all(np.asarray(metrics["env_steps"]) == [400, 800])  # 200-step episodes
    actions = reinforce.act(config, state, jnp.zeros((3, 3)), jax.random.key(1), greedy=False)
    chex.assert_shape(actions, (3, 1))
    assert jnp.issubdtype(actions.dtype, jnp.floating)


# ---------------------------------------------------------------------------------------------
# Refusals: a space an algorithm cannot act in or read, at Config construction
# ---------------------------------------------------------------------------------------------


class DictActions(ProbeEnv):
    def action_space(self, params=None):
        return spaces.Dict({"move": spaces.Discrete(2), "torque": spaces.Box(-1.0, 1.0, (1,))})


class MatrixActions(ProbeEnv):
    def action_space(self, params=None):
        return spaces.Box(-1.0, 1.0, (2, 2), jnp.float32)


class DictObservation(ProbeEnv):
    def observation_space(self, params=None):
        return spaces.Dict({"position": spaces.Box(-1.0, 1.0, (1,))})


register("Probe-DictActions-v0", DictActions)
register("Probe-MatrixActions-v0", MatrixActions)
register("Probe-DictObservation-v0", DictObservation)


@pytest.mark.parametrize(
    "make_config, message",
    [
        (
            lambda: dqn.Config(env_id="Pendulum-v1"),
            "Config.env_id = 'Pendulum-v1' is invalid for DQN: its action space is "
            "Box(low=-2, high=2, shape=(1,)) and DQN acts only in Discrete action spaces; "
            "algorithms that can run 'Pendulum-v1': PPO, REINFORCE, SAC, TD3",
        ),
        (
            lambda: q_learning.Config(env_id="MountainCarContinuous-v0"),
            "Config.env_id = 'MountainCarContinuous-v0' is invalid for Q-learning: its action "
            "space is Box(low=-1, high=1, shape=(1,)) and Q-learning acts only in Discrete "
            "action spaces; algorithms that can run 'MountainCarContinuous-v0': PPO, REINFORCE, SAC, "
            "TD3",
        ),
        (
            lambda: ppo.Config(env_id="FrozenLake-v1"),
            "Config.env_id = 'FrozenLake-v1' is invalid for PPO: its observation space is "
            "Discrete(16) and PPO reads only Box observation spaces; algorithms that can run "
            "'FrozenLake-v1': Q-learning",
        ),
        (
            lambda: q_learning.Config(env_id="Breakout-MinAtar"),
            "Config.env_id = 'Breakout-MinAtar' is invalid for Q-learning: its observation space "
            "is Box(low=0, high=1, shape=(10, 10, 4)) and Q-learning reads only Discrete "
            "observation spaces; algorithms that can run 'Breakout-MinAtar': DQN, PPO, PQN, "
            "REINFORCE",
        ),
        (
            lambda: ppo.Config(env_id="Probe-DictActions-v0"),
            "Config.env_id = 'Probe-DictActions-v0' is invalid for PPO: its action space is "
            "Dict(keys=['move', 'torque']) and PPO acts only in Discrete or Box action spaces; "
            "no rljax algorithm can run 'Probe-DictActions-v0'",
        ),
        (
            lambda: reinforce.Config(env_id="Probe-MatrixActions-v0"),
            "Config.env_id = 'Probe-MatrixActions-v0' is invalid for REINFORCE: its action space "
            "is Box(low=-1, high=1, shape=(2, 2)) and REINFORCE acts only in Discrete or Box "
            "action spaces; no rljax algorithm can run 'Probe-MatrixActions-v0'",
        ),
        (
            lambda: dqn.Config(env_id="Probe-DictObservation-v0"),
            "Config.env_id = 'Probe-DictObservation-v0' is invalid for DQN: its observation space "
            "is Dict(keys=['position']) and DQN reads only Box observation spaces; "
            "no rljax algorithm can run 'Probe-DictObservation-v0'",
        ),
    ],
)
def test_a_space_the_algorithm_cannot_handle_is_refused_naming_env_space_and_alternatives(
    make_config, message
):
    with pytest.raises(ValueError) as error:
        make_config()
    assert str(error.value) == message


def test_the_spaces_every_algorithm_accepts_are_not_refused():
    ppo.Config(env_id="Pendulum-v1")
    reinforce.Config(env_id="MountainCarContinuous-v0")
    dqn.Config(env_id="Breakout-MinAtar")
    q_learning.Config(env_id="FrozenLake-v1")


# ---------------------------------------------------------------------------------------------
# Image observations (MinAtar [10, 10, C]) flattened for the MLPs
# ---------------------------------------------------------------------------------------------


def test_flatten_observations_keeps_leading_axes_and_casts_to_float():
    obs = np.arange(2 * 3 * 10 * 10 * 4).reshape(2, 3, 10, 10, 4).astype(np.int32)
    flat = flatten_observations(jnp.asarray(obs), 3)
    chex.assert_shape(flat, (2, 3, 400))
    assert jnp.issubdtype(flat.dtype, jnp.floating)
    np.testing.assert_array_equal(flat, obs.reshape(2, 3, 400).astype(np.float32))
    vector = jnp.ones((5, 4), jnp.float32)
    assert flatten_observations(vector, 1) is vector


def _assert_finite_metrics(metrics, iterations):
    for name, values in metrics.items():
        chex.assert_shape(values, (iterations,))
        assert np.all(np.isfinite(np.asarray(values, float))), name
    assert not np.any(metrics["diverged"])


@pytest.mark.timeout(120)
def test_ppo_runs_on_breakout_minatar_with_finite_metrics():
    config = ppo.Config(
        env_id="Breakout-MinAtar", num_envs=2, num_steps=16, total_timesteps=64, num_minibatches=2,
        update_epochs=1, actor_hidden=(16,), critic_hidden=(16,),
    )
    state, metrics = jax.jit(ppo.train)(jax.random.key(0), config)
    _assert_finite_metrics(metrics, 2)
    # MinAtar's [10, 10, 4] frames go through the CNN torso: a 3x3 conv of 16 filters (VALID),
    # 8 x 8 x 16 = 1024 features into the first dense layer
    chex.assert_shape(state.params["params"]["actor_conv"]["Conv_0"]["kernel"], (3, 3, 4, 16))
    chex.assert_shape(state.params["params"]["actor"]["Dense_0"]["kernel"], (1024, 16))
    obs = state.runner.obs
    chex.assert_shape(obs, (2, 10, 10, 4))
    actions = ppo.act(config, state, obs, jax.random.key(1))
    chex.assert_shape(actions, (2,))
    assert actions.dtype == jnp.int32


@pytest.mark.timeout(120)
def test_dqn_runs_on_breakout_minatar_with_finite_metrics():
    config = dqn.Config(
        env_id="Breakout-MinAtar", num_envs=2, buffer_size=64, batch_size=8, total_timesteps=48,
        learning_starts=8, train_frequency=2, target_update_interval=8, epsilon_decay_steps=20,
        hidden_sizes=(16,),
    )
    state, metrics = jax.jit(dqn.train)(jax.random.key(0), config)
    _assert_finite_metrics(metrics, 24)
    assert float(jnp.max(metrics["q_loss"])) > 0.0  # gradient steps happened
    chex.assert_shape(state.params["params"]["ConvTorso_0"]["Conv_0"]["kernel"], (3, 3, 4, 16))
    chex.assert_shape(state.params["params"]["MLP_0"]["Dense_0"]["kernel"], (1024, 16))
    chex.assert_shape(dqn.act(config, state, state.runner.obs, jax.random.key(1)), (2,))
