"""Running normalisation (rljax.core.normalize, issue 37): the statistics against numpy over the
same stream, through an algorithm's iterations (PPO, REINFORCE, SAC, TD3, DQN, PQN), across a
chunk boundary and a checkpoint resume; acting and evaluation with the frozen statistics; the
Config fields that switch it on."""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import probe_envs  # noqa: F401  (registers the Probe-* environments)
from rljax.algos import dqn, ppo, pqn, reinforce, sac, td3
from rljax.core import normalize, off_policy, replay
from rljax.core.returns import q_lambda_returns
from rljax.runtime import checkpoint

PRIOR = 1e-4  # SB3's pseudo-count of a prior observation with mean 0 and variance 1


def stream_moments(stream: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Mean and variance of `stream` [n, *shape] joined with SB3's prior (count 1e-4, mean 0,
    var 1), from the definition: mean = sum x / (n + c), var = (c (1 + m^2) + sum (x - m)^2) / (n + c)."""
    stream = np.asarray(stream, np.float64)
    n = stream.shape[0]
    mean = stream.sum(0) / (n + PRIOR)
    var = (PRIOR * (1.0 + mean**2) + np.square(stream - mean).sum(0)) / (n + PRIOR)
    return mean, var, n + PRIOR


def numpy_standardise(x, mean, var) -> np.ndarray:
    """SB3's clip((x - mean) / sqrt(var + 1e-8), -10, 10), in numpy."""
    return np.clip((np.asarray(x) - np.asarray(mean)) / np.sqrt(np.asarray(var) + 1e-8), -10, 10)


def numpy_running_returns(rewards: np.ndarray, dones: np.ndarray, gamma: float) -> np.ndarray:
    """VecNormalize's per-env discounted return at every step [T, N], a loop over steps."""
    ret = np.zeros(rewards.shape[1])
    out = []
    for r, d in zip(rewards, dones):
        ret = gamma * ret + r
        out.append(ret.copy())
        ret[d] = 0.0
    return np.stack(out)


def assert_statistics_of_stream(normalizer, obs, rewards, dones, gamma: float = 0.9) -> None:
    """`normalizer`'s statistics are numpy's over the stream: the moments of every observation
    `obs` [n, ...], those of the running discounted returns of `rewards` and `dones` [T, N]
    (reset where an episode ends), and the running return each env is left with."""
    rewards, dones = np.asarray(rewards), np.asarray(dones)
    chex.assert_trees_all_close(tuple(normalizer.obs), stream_moments(obs), rtol=1e-4)
    returns = numpy_running_returns(rewards, dones, gamma)
    chex.assert_trees_all_close(tuple(normalizer.returns.stats), stream_moments(returns.reshape(-1)), rtol=1e-4)
    chex.assert_trees_all_close(normalizer.returns.returns, returns[-1] * ~dones[-1], rtol=1e-5)


def on_policy_stream(module, config, collect, iterations: int = 3):
    """(state after `iterations` iterations, and the stream they acted on: observations
    [iterations * T * N, obs_dim], rewards and dones [iterations * T, N]), the stream rebuilt
    by `collect(state, rollout_key, parts)` -> transitions with iterate's own rollout key."""
    parts = module.make_parts(config)
    state = module.init(jax.random.key(0), config)
    step = jax.jit(lambda s: module.iterate(s, config, parts))
    observations, rewards, dones = [], [], []
    for _ in range(iterations):
        _, rollout_key, _ = jax.random.split(state.rng, 3)
        transitions = collect(state, rollout_key, parts)
        observations.append(np.asarray(transitions.obs))
        rewards.append(np.asarray(transitions.reward))
        dones.append(np.asarray(transitions.terminated | transitions.truncated))
        state, _ = step(state)
    observations = np.concatenate(observations)
    return state, observations.reshape(-1, observations.shape[-1]), np.concatenate(rewards), np.concatenate(dones)


def test_merged_batches_are_the_mean_and_variance_of_the_whole_stream():
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 2.0, size=(7, 3, 2)) for _ in range(4)]
    masks = [rng.random((7, 3)) < 0.6 for _ in range(4)]
    stats = normalize.running_mean_std((2,))
    masked = normalize.running_mean_std((2,))
    for batch, mask in zip(batches, masks):
        stats = normalize.merge(stats, jnp.asarray(batch, jnp.float32))
        masked = normalize.merge(masked, jnp.asarray(batch, jnp.float32), jnp.asarray(mask))
    whole = np.concatenate([b.reshape(-1, 2) for b in batches])
    mean, var, count = stream_moments(whole)
    chex.assert_trees_all_close(tuple(stats), (mean, var, count), rtol=1e-5)
    # and (the prior's weight is 1e-4 / 84) numpy's own mean and variance
    chex.assert_trees_all_close((stats.mean, stats.var), (whole.mean(0), whole.var(0)), rtol=1e-5)
    kept = np.concatenate([b[m] for b, m in zip(batches, masks)])
    chex.assert_trees_all_close(tuple(masked), stream_moments(kept), rtol=1e-5)


def test_standardize_clips_at_ten_standard_deviations():
    stats = normalize.RunningMeanStd(jnp.array([1.0, -2.0]), jnp.array([4.0, 0.25]), jnp.array(5.0))
    x = jnp.array([[2.0, -2.0], [100.0, -100.0]])
    expected = np.array([[0.5, 0.0], [10.0, -10.0]])  # (x - mean) / sqrt(var), clipped to 10
    chex.assert_trees_all_close(normalize.standardize(stats, x), expected, rtol=1e-6)


def small_ppo(**fields) -> ppo.Config:
    base = dict(env_id="CartPole-v1", num_envs=3, num_steps=16, num_minibatches=2, update_epochs=1,
                total_timesteps=3 * 16 * 5, actor_hidden=(8,), critic_hidden=(8,), gamma=0.9,
                normalize_observations=True, normalize_rewards=True)
    return ppo.Config(**{**base, **fields})


def test_ppo_statistics_are_those_of_every_observation_and_return_it_acted_on():
    """Three iterations, the stream rebuilt with iterate's own keys: the observation statistics
    are numpy's moments of all 3 x 16 x 3 observations, the return statistics those of the
    running discounted returns, which carry across iterations and reset at episode ends."""
    config = small_ppo()
    state, obs, rewards, dones = on_policy_stream(ppo, config, lambda state, key, parts: ppo.collect(
        key, state.params, state.runner, config, parts, state.normalizer)[1])
    assert obs.shape == (3 * 16 * 3, 4) and dones.any()  # the resets were exercised
    assert_statistics_of_stream(state.normalizer, obs, rewards, dones)


def resumed_and_whole(module, name: str, config, iterations: int, tmp_path):
    """(state after iterations/2 + iterations/2 with a checkpoint save and load between, state
    after all of them in one run), from key 1; the loaded statistics equal the saved ones."""
    run = jax.jit(module.run, static_argnums=(1, 2))
    state = module.init(jax.random.key(1), config)
    whole, _ = run(state, config, iterations)
    first, _ = run(state, config, iterations // 2)
    path = checkpoint.save(tmp_path / "run.ckpt", name, config, first)
    loaded = checkpoint.load(path, config).state
    chex.assert_trees_all_equal(loaded.normalizer, first.normalizer)
    resumed, _ = run(loaded, config, iterations // 2)
    return resumed, whole


def test_the_statistics_continue_across_a_chunk_boundary_and_a_checkpoint_resume(tmp_path):
    """2 + 2 iterations, with a save and load between, give bitwise the state of 4 in one go."""
    config = small_ppo()
    resumed, whole = resumed_and_whole(ppo, "ppo", config, 4, tmp_path)
    chex.assert_trees_all_equal(resumed.normalizer, whole.normalizer)
    chex.assert_trees_all_equal(resumed.params, whole.params)
    assert float(whole.normalizer.obs.count) == pytest.approx(4 * 16 * 3 + PRIOR)


def test_act_standardises_by_the_frozen_statistics_and_evaluate_depends_on_them():
    """act(obs) under the state's statistics = act, without normalisation, of numpy's
    clip((obs - mean) / sqrt(var + 1e-8), -10, 10); moving the statistics changes the greedy
    actions and the evaluation returns; evaluating leaves the statistics where they were."""
    config = small_ppo(normalize_rewards=False)
    state, _ = jax.jit(ppo.train, static_argnums=1)(jax.random.key(2), config)
    stats = state.normalizer.obs
    obs = jax.random.normal(jax.random.key(3), (64, 4)) * 0.3
    expected_input = numpy_standardise(obs, stats.mean, stats.var)
    plain_config = small_ppo(normalize_observations=False, normalize_rewards=False)
    plain_state = state.replace(normalizer=normalize.OFF)
    key = jax.random.key(4)
    chex.assert_trees_all_equal(
        ppo.act(config, state, obs, key),
        ppo.act(plain_config, plain_state, jnp.asarray(expected_input, obs.dtype), key),
    )
    # stats centred far from the data: every input clips, so the greedy actions change
    shifted = state.replace(normalizer=normalize.Normalizer(stats._replace(mean=stats.mean + 5.0), None))
    assert np.any(np.asarray(ppo.act(config, shifted, obs, key)) != np.asarray(ppo.act(config, state, obs, key)))
    before = jax.tree.map(np.asarray, state.normalizer)
    returns = jax.jit(ppo.evaluate, static_argnums=(1, 3))(jax.random.key(5), config, state, 8)
    shifted_returns = jax.jit(ppo.evaluate, static_argnums=(1, 3))(jax.random.key(5), config, shifted, 8)
    assert not np.array_equal(np.asarray(returns), np.asarray(shifted_returns))
    chex.assert_trees_all_equal(jax.tree.map(np.asarray, state.normalizer), before)


def test_normalize_rewards_divides_the_rewards_gae_sees_by_the_return_std_and_clips_at_ten():
    """Probe-ConstantReward: reward 1 and an episode end at every step, so each target is the
    scaled reward: 1 / sqrt(4 + 1e-8) = 0.5 at return variance 4, and min(1 / 0.01, 10) = 10 at
    variance 1e-4; the transitions keep the env's reward 1."""
    config = ppo.Config(env_id="Probe-ConstantReward-v0", num_envs=2, num_steps=4, num_minibatches=1,
                        update_epochs=1, total_timesteps=8, actor_hidden=(4,), critic_hidden=(4,),
                        normalize_rewards=True)
    parts = ppo.make_parts(config)
    state = ppo.init(jax.random.key(0), config)
    for var, target in ((4.0, 0.5), (1e-4, 10.0)):
        returns = state.normalizer.returns
        normalizer = normalize.Normalizer(None, returns._replace(stats=returns.stats._replace(var=jnp.asarray(var))))
        _, transitions, _, _, targets = ppo.collect(
            state.rng, state.params, state.runner, config, parts, normalizer
        )
        chex.assert_trees_all_close(targets, np.full((4, 2), target), rtol=1e-5)
        chex.assert_trees_all_equal(transitions.reward, np.ones((4, 2), np.float32))


def test_normalize_observations_feeds_the_networks_standardised_observations_in_the_rollout():
    """The rollout's values are the critic's at numpy-standardised observations, and an
    iteration's loss batch is standardised with the statistics the rollout used."""
    config = small_ppo(normalize_rewards=False)
    parts = ppo.make_parts(config)
    state = ppo.init(jax.random.key(0), config)
    stats = normalize.RunningMeanStd(jnp.array([0.1, -0.2, 0.03, 0.4]), jnp.array([0.01, 0.5, 2.0, 0.04]), jnp.array(10.0))
    normalizer = normalize.Normalizer(stats, None)
    _, transitions, _, _, _ = ppo.collect(state.rng, state.params, state.runner, config, parts, normalizer)
    standardised = numpy_standardise(transitions.obs, stats.mean, stats.var)
    values = parts.network.apply(state.params, jnp.asarray(standardised, jnp.float32), method=ppo.ActorCritic.value)
    chex.assert_trees_all_close(transitions.extras["value"], values, rtol=1e-5, atol=1e-6)


def test_both_fields_are_off_by_default_and_leave_no_state():
    for module in (ppo, reinforce, sac, td3, dqn, pqn):
        config = module.Config()
        assert not config.normalize_observations and not config.normalize_rewards
        state = jax.eval_shape(module.init, jax.random.key(0), config)
        assert jax.tree.leaves(state.normalizer) == []


def small_reinforce(**fields) -> reinforce.Config:
    base = dict(env_id="CartPole-v1", num_envs=3, total_timesteps=3 * 500 * 2, policy_hidden=(8,),
                value_hidden=(8,), gamma=0.9, normalize_observations=True, normalize_rewards=True)
    return reinforce.Config(**{**base, **fields})


def test_reinforce_statistics_are_those_of_its_episodes_real_steps():
    """Two updates: the observation statistics are the moments of the real (unmasked) steps'
    observations, the return statistics of each episode's running discounted return."""
    config = small_reinforce()
    parts = reinforce.make_parts(config)
    state = reinforce.init(jax.random.key(0), config)
    step = jax.jit(lambda s: reinforce.iterate(s, config, parts))
    observations, returns = [], []
    for _ in range(2):
        _, key = jax.random.split(state.rng)
        batch = reinforce.collect_episodes(key, config, state.params["policy"], parts.env, parts.env_params, state.normalizer)
        mask = np.asarray(batch.mask)
        observations.append(np.asarray(batch.obs)[mask])
        running = numpy_running_returns(np.asarray(batch.reward), np.zeros_like(mask), 0.9)
        returns.append(running[mask])
        state, _ = step(state)
    chex.assert_trees_all_close(tuple(state.normalizer.obs), stream_moments(np.concatenate(observations)), rtol=1e-4)
    chex.assert_trees_all_close(tuple(state.normalizer.returns.stats), stream_moments(np.concatenate(returns)), rtol=1e-4)


def test_reinforce_acts_and_learns_on_standardised_observations_and_scaled_rewards():
    """act = act without normalisation on numpy-standardised observations; the returns-to-go
    are of rewards / sqrt(var_return + 1e-8) (CartPole's reward 1 at variance 4: 0.5 a step)."""
    config = small_reinforce()
    parts = reinforce.make_parts(config)
    state = jax.jit(reinforce.init)(jax.random.key(0), config)
    stats = normalize.RunningMeanStd(jnp.array([0.1, -0.2, 0.03, 0.4]), jnp.array([0.01, 0.5, 2.0, 0.04]), jnp.array(10.0))
    ret = state.normalizer.returns
    normalizer = normalize.Normalizer(stats, ret._replace(stats=ret.stats._replace(var=jnp.asarray(4.0))))
    state = state.replace(normalizer=normalizer)
    obs = jax.random.normal(jax.random.key(3), (64, 4)) * 0.3
    standardised = numpy_standardise(obs, stats.mean, stats.var)
    plain = small_reinforce(normalize_observations=False, normalize_rewards=False)
    plain_state = state.replace(normalizer=normalize.OFF)
    key = jax.random.key(4)
    act = jax.jit(reinforce.act)  # each call one program (op by op: one per operation)
    greedy_on_standardised = act(plain, plain_state, jnp.asarray(standardised, jnp.float32), key)
    # the check can tell: the greedy actions on the raw observations are other ones
    assert not np.array_equal(act(plain, plain_state, obs, key), greedy_on_standardised)
    chex.assert_trees_all_equal(act(config, state, obs, key), greedy_on_standardised)
    batch = jax.jit(lambda normalizer: reinforce.collect_episodes(
        jax.random.key(5), config, state.params["policy"], parts.env, parts.env_params, normalizer))(normalizer)
    length = int(batch.episode_length[0])
    expected = 0.5 * (1 - 0.9 ** np.arange(length, 0, -1)) / (1 - 0.9)  # sum of 0.5 * 0.9^k to the end
    chex.assert_trees_all_close(batch.returns[:length, 0], expected, rtol=1e-5)


def test_reinforces_update_acts_and_learns_on_observations_standardised_by_the_statistics_before_it():
    """Pendulum-v1 (every episode cut at 200 steps) with a value baseline that bootstraps the
    cut: the update's losses are `loss_gradients` on its episodes played by the policy on
    standardised observations (continuous actions: any other input moves them), with the
    observations and the final observation standardised here in numpy by the statistics the
    update started with (not those it ends with)."""
    config = reinforce.Config(env_id="Pendulum-v1", num_envs=2, total_timesteps=2 * 200 * 2,
                              policy_hidden=(8,), value_hidden=(8,), baseline="value",
                              bootstrap_truncation=True, normalize_observations=True)
    parts = reinforce.make_parts(config)
    state = reinforce.init(jax.random.key(0), config)
    stats = normalize.RunningMeanStd(jnp.array([0.5, -0.3, 1.0]), jnp.array([0.2, 0.6, 3.0]),
                                     jnp.array(50.0))
    state = state.replace(normalizer=state.normalizer._replace(obs=stats))
    _, metrics = jax.jit(lambda s: reinforce.iterate(s, config, parts))(state)

    _, episodes_key = jax.random.split(state.rng)
    batch = jax.jit(lambda k: reinforce.collect_episodes(
        k, config, state.params["policy"], parts.env, parts.env_params, state.normalizer))(episodes_key)
    assert bool(jnp.all(batch.reached_limit))
    standardise = lambda x: jnp.asarray(numpy_standardise(x, stats.mean, stats.var))  # noqa: E731
    losses = jax.jit(lambda b: reinforce.loss_gradients(state.params, b, config, parts.env, parts.env_params))
    by_hand = losses(batch._replace(obs=standardise(batch.obs), final_obs=standardise(batch.final_obs)))
    np.testing.assert_allclose(metrics["policy_loss"], by_hand.policy_loss, rtol=1e-5)
    np.testing.assert_allclose(metrics["value_loss"], by_hand.value_loss, rtol=1e-5)
    # the check can tell: unstandardised final observations give another value loss
    raw_final = losses(batch._replace(obs=standardise(batch.obs)))
    assert abs(float(raw_final.value_loss) / float(by_hand.value_loss) - 1) > 1e-4


# --- SAC and TD3: raw observations and rewards in the buffer, normalised when sampled ---------

PENDULUM_LIMIT = 200  # Pendulum-v1's time limit: both envs' episodes end at vector step 199


def small_off_policy(module, **fields):
    base = dict(env_id="Pendulum-v1", num_envs=2, train_frequency=2, total_timesteps=2 * 250,
                learning_starts=2 * 250, batch_size=8, buffer_size=2 * 250, actor_hidden=(8,),
                critic_hidden=(8,), gamma=0.9, normalize_observations=True, normalize_rewards=True)
    return module.Config(**{**base, **fields})


@pytest.mark.parametrize("module", [sac, td3], ids=["sac", "td3"])
def test_off_policy_statistics_are_those_of_every_observation_and_return_in_the_buffer(module):
    """250 vector steps of 2 envs (TD3: 2 vector steps an iteration), the buffer holding them
    all in step-major order: the observation statistics are numpy's moments of its 500
    observations, the return statistics those of the running discounted returns, reset where
    the 200-step episodes end; the running return left is that of the last 50 steps."""
    config = small_off_policy(module)
    state, _ = jax.jit(module.train, static_argnums=1)(jax.random.key(0), config)
    assert int(state.buffer.size) == 500
    dones = np.zeros((250, 2), bool)
    dones[PENDULUM_LIMIT - 1] = True
    assert_statistics_of_stream(state.normalizer, state.buffer.storage.obs,
                                state.buffer.storage.reward.reshape(250, 2), dones)


@pytest.mark.bitwise_across_programs
def test_off_policy_statistics_continue_across_a_chunk_boundary_and_a_checkpoint_resume(tmp_path):
    """TD3, learning from step 100: 60 + 60 iterations with a save and load between give the
    buffer, the statistics and the parameters of 120 in one go, bit for bit."""
    config = small_off_policy(td3, learning_starts=100, total_timesteps=480, buffer_size=480)
    resumed, whole = resumed_and_whole(td3, "td3", config, 120, tmp_path)
    chex.assert_trees_all_equal(resumed.buffer, whole.buffer)
    chex.assert_trees_all_equal(resumed.normalizer, whole.normalizer)
    chex.assert_trees_all_equal(resumed.params, whole.params)
    assert float(whole.normalizer.obs.count) == pytest.approx(480 + PRIOR)


def test_off_policy_acts_and_learns_on_observations_standardised_by_the_statistics_before_it():
    """One SAC iteration through `off_policy.iterate` with a policy and an update that report
    what they see: the policy acts on numpy-standardised observations, the gradient step's
    batch is the sampled one with both observations standardised and the rewards divided by
    sqrt(4 + 1e-8), all by the statistics the iteration started with; at its end those hold
    the two new observations (raw moments, by hand)."""
    config = small_off_policy(sac, learning_starts=0, total_timesteps=2, buffer_size=8)
    parts = sac.make_parts(config)
    state = sac.init(jax.random.key(0), config)
    mean0, var0 = np.array([0.5, -0.3, 1.0]), np.array([0.2, 0.6, 3.0])
    stats = normalize.RunningMeanStd(jnp.asarray(mean0, jnp.float32), jnp.asarray(var0, jnp.float32),
                                     jnp.asarray(10.0))
    returns = state.normalizer.returns
    state = state.replace(normalizer=normalize.Normalizer(
        stats, returns._replace(stats=returns.stats._replace(var=jnp.asarray(4.0)))))
    noise = jax.tree.map(lambda x: x[0], sac.draw_noise(state, 1, config, parts))

    def policy(params, obs, step_noise):
        return jnp.tanh(obs[:, :1])

    def update(learner, batch, normals, update_actor):
        return learner, {"obs": jnp.sum(batch.obs), "next_obs": jnp.sum(batch.next_obs),
                         "reward": jnp.sum(batch.reward)}

    new_state, metrics = jax.jit(lambda s: off_policy.iterate(
        s, config, parts, noise, policy, update, ("obs", "next_obs", "reward")))(state)
    standardise = lambda x: numpy_standardise(np.asarray(x, np.float64), mean0, var0)  # noqa: E731
    raw = np.asarray(new_state.buffer.storage.obs[:2], np.float64)
    chex.assert_trees_all_close(new_state.buffer.storage.action[:2], np.tanh(standardise(raw)[:, :1]),
                                rtol=1e-5)
    batch = replay.sample_from_bits(new_state.buffer, noise.sample_bits[0, 0])
    expected = {"obs": standardise(batch.obs).sum(), "next_obs": standardise(batch.next_obs).sum(),
                "reward": (np.asarray(batch.reward, np.float64) / np.sqrt(4.0 + 1e-8)).sum()}
    chex.assert_trees_all_close({k: metrics[k] for k in expected}, expected, rtol=1e-5)
    mean = (10.0 * mean0 + raw.sum(0)) / 12.0
    var = (10.0 * (var0 + mean0**2) + np.square(raw).sum(0)) / 12.0 - mean**2
    chex.assert_trees_all_close(tuple(new_state.normalizer.obs), (mean, var, 12.0), rtol=1e-4)


@pytest.mark.parametrize("module", [sac, td3], ids=["sac", "td3"])
def test_off_policy_act_standardises_by_the_frozen_statistics_and_evaluate_depends_on_them(module):
    """act = act without normalisation on numpy-standardised observations; statistics moved far
    from the data change the greedy actions and the evaluation; evaluating leaves them alone."""
    config = small_off_policy(module, normalize_rewards=False)
    state, _ = jax.jit(module.train, static_argnums=1)(jax.random.key(2), config)
    stats = state.normalizer.obs
    obs = jax.random.normal(jax.random.key(3), (64, 3))
    expected_input = numpy_standardise(obs, stats.mean, stats.var)
    plain = small_off_policy(module, normalize_observations=False, normalize_rewards=False)
    plain_state = state.replace(normalizer=normalize.OFF)
    key = jax.random.key(4)
    on_standardised = module.act(plain, plain_state, jnp.asarray(expected_input, obs.dtype), key)
    assert not np.allclose(module.act(plain, plain_state, obs, key), on_standardised)  # it can tell
    chex.assert_trees_all_close(module.act(config, state, obs, key), on_standardised, rtol=1e-6)
    shifted = state.replace(normalizer=normalize.Normalizer(stats._replace(mean=stats.mean + 5.0), None))
    before = jax.tree.map(np.asarray, state.normalizer)
    evaluate = jax.jit(module.evaluate, static_argnums=(1, 3))
    returns, shifted_returns = evaluate(jax.random.key(5), config, state, 2), evaluate(jax.random.key(5), config, shifted, 2)
    assert not np.allclose(np.asarray(returns), np.asarray(shifted_returns))
    chex.assert_trees_all_equal(jax.tree.map(np.asarray, state.normalizer), before)


# --- DQN (raw in the buffer, as SAC's and TD3's) and PQN (on its rollout, as PPO's) ------------

STATS = normalize.RunningMeanStd(jnp.array([0.1, -0.2, 0.03, 0.4]), jnp.array([0.01, 0.5, 2.0, 0.04]),
                                 jnp.array(10.0))  # CartPole-sized statistics far from the prior


def small_dqn(**fields) -> dqn.Config:
    base = dict(env_id="CartPole-v1", num_envs=2, train_frequency=2, total_timesteps=400,
                learning_starts=400, buffer_size=400, batch_size=8, target_update_interval=2,
                hidden_sizes=(8,), gamma=0.9, normalize_observations=True, normalize_rewards=True)
    return dqn.Config(**{**base, **fields})


def test_dqn_statistics_are_those_of_every_observation_and_return_in_the_buffer():
    """200 vector steps of 2 CartPole envs, all of them in the buffer (step-major): the
    observation statistics are numpy's moments of its 400 observations, the return statistics
    those of the running discounted returns, reset where the episodes end (no time-limit cut in
    200 steps, so an end is a termination)."""
    config = small_dqn()
    state, _ = jax.jit(dqn.train, static_argnums=1)(jax.random.key(0), config)
    assert int(state.buffer.size) == 400
    dones = np.asarray(state.buffer.storage.terminated).reshape(200, 2)
    assert dones.any()
    assert_statistics_of_stream(state.normalizer, state.buffer.storage.obs,
                                state.buffer.storage.reward.reshape(200, 2), dones)


def test_dqn_acts_and_learns_on_observations_standardised_by_the_statistics_before_it():
    """One greedy DQN iteration from a buffer of 8 steps, with set statistics: the actions are
    the argmax of Q at numpy-standardised observations; the loss and mean Q are those of the
    sampled batch with both observations standardised and the rewards divided by
    sqrt(4 + 1e-8), by hand in numpy from the networks' outputs."""
    config = small_dqn(learning_starts=0, total_timesteps=10, buffer_size=10, epsilon_start=0.0,
                       epsilon_end=0.0, target_update_interval=100)
    parts = dqn.make_parts(config)
    state = jax.jit(dqn.init)(jax.random.key(0), config)
    state = state.replace(target_params=jax.tree.map(lambda x: x * 1.5, state.params))  # target != online
    step = jax.jit(lambda s: dqn.iterate(s, config, parts))
    for _ in range(4):
        state, _ = step(state)  # 8 steps in the buffer
    returns = state.normalizer.returns
    state = state.replace(normalizer=normalize.Normalizer(
        STATS, returns._replace(stats=returns.stats._replace(var=jnp.asarray(4.0)))))
    noise = jax.jit(lambda s: jax.tree.map(lambda x: x[0], dqn.draw_noise(s, 1, config, parts)))(state)
    new_state, metrics = jax.jit(lambda s: dqn.iterate(s, config, parts, noise))(state)

    standardise = lambda x: jnp.asarray(numpy_standardise(x, STATS.mean, STATS.var), jnp.float32)  # noqa: E731
    q = lambda params, x: np.asarray(parts.network.apply(params, standardise(x)), np.float64)  # noqa: E731
    stored = jax.tree.map(lambda x: x[8:10], new_state.buffer.storage)
    chex.assert_trees_all_equal(stored.action, np.argmax(q(state.params, stored.obs), axis=-1).astype(np.int32))
    batch = replay.sample_from_bits(new_state.buffer, noise.sample_bits[0])
    chosen = np.take_along_axis(q(state.params, batch.obs), np.asarray(batch.action)[:, None], axis=-1)[:, 0]
    reward = np.asarray(batch.reward, np.float64) / np.sqrt(4.0 + 1e-8)
    target = reward + 0.9 * (1 - np.asarray(batch.terminated)) * q(state.target_params, batch.next_obs).max(-1)
    chex.assert_trees_all_close((metrics["q_loss"], metrics["q_mean"]),
                                (np.mean(np.square(chosen - target)), chosen.mean()), rtol=1e-4)


@pytest.mark.parametrize("module", [dqn, pqn], ids=["dqn", "pqn"])
def test_q_learning_running_returns_restart_at_a_time_limit_cut(module):
    """Probe-TimeLimit (reward 1, never terminates, cut after 3 steps), 8 steps of one env,
    gamma 0.9: the running returns are 1, 1.9, 2.71 (cut: restart), 1, 1.9, 2.71, 1, 1.9, by
    hand, and the statistics are their moments."""
    if module is dqn:
        config = dqn.Config(env_id="Probe-TimeLimit-v0", num_envs=1, train_frequency=1, total_timesteps=8,
                            learning_starts=8, buffer_size=8, batch_size=2, target_update_interval=1,
                            hidden_sizes=(4,), gamma=0.9, normalize_rewards=True)
    else:
        config = pqn.Config(env_id="Probe-TimeLimit-v0", num_envs=1, num_steps=4, num_minibatches=1,
                            update_epochs=1, total_timesteps=8, hidden_sizes=(4,), gamma=0.9,
                            normalize_rewards=True)
    state, _ = jax.jit(module.train, static_argnums=1)(jax.random.key(0), config)
    returns = np.array([1.0, 1.9, 2.71, 1.0, 1.9, 2.71, 1.0, 1.9])
    chex.assert_trees_all_close(tuple(state.normalizer.returns.stats), stream_moments(returns), rtol=1e-5)
    chex.assert_trees_all_close(state.normalizer.returns.returns, np.array([1.9]), rtol=1e-6)


def small_pqn(**fields) -> pqn.Config:
    base = dict(env_id="CartPole-v1", num_envs=3, num_steps=16, num_minibatches=2, update_epochs=1,
                total_timesteps=3 * 16 * 3, hidden_sizes=(8,), gamma=0.9,
                normalize_observations=True, normalize_rewards=True)
    return pqn.Config(**{**base, **fields})


def test_pqn_statistics_are_those_of_every_observation_and_return_it_acted_on():
    """Three iterations, the stream rebuilt with iterate's own keys and epsilon: numpy's moments
    of the 3 x 16 x 3 observations and of the running discounted returns across iterations."""
    config = small_pqn()
    state, obs, rewards, dones = on_policy_stream(pqn, config, lambda state, key, parts: pqn.collect(
        key, state.params, state.runner, pqn.epsilon_at(config, state.iteration), config, parts,
        state.normalizer)[1])
    assert obs.shape == (3 * 16 * 3, 4) and dones.any()
    assert_statistics_of_stream(state.normalizer, obs, rewards, dones)


def test_pqn_targets_scale_the_rewards_by_the_return_std_then_by_reward_scale():
    """Probe-ConstantReward (reward 1, an end at every step): each target is the reward
    normalised, clipped, then times reward_scale 0.1: 0.1 / sqrt(4 + 1e-8) = 0.05 at return
    variance 4, and 0.1 min(1 / 0.01, 10) = 1 at variance 1e-4 (the clip comes first)."""
    config = pqn.Config(env_id="Probe-ConstantReward-v0", num_envs=2, num_steps=4, num_minibatches=1,
                        update_epochs=1, total_timesteps=8, hidden_sizes=(4,), normalize_rewards=True)
    parts = pqn.make_parts(config)
    state = pqn.init(jax.random.key(0), config)
    for var, target in ((4.0, 0.05), (1e-4, 1.0)):
        returns = state.normalizer.returns
        normalizer = normalize.Normalizer(None, returns._replace(stats=returns.stats._replace(var=jnp.asarray(var))))
        _, transitions, _, targets = pqn.collect(state.rng, state.params, state.runner, 0.5, config, parts, normalizer)
        chex.assert_trees_all_close(targets, np.full((4, 2), target), rtol=1e-5)
        chex.assert_trees_all_equal(transitions.reward, np.ones((4, 2), np.float32))


def test_pqn_acts_and_learns_on_observations_standardised_by_the_statistics_before_it():
    """Greedy PQN (epsilon 0), set statistics: the rollout's actions are the argmax of Q at
    numpy-standardised observations, and the iteration's parameters are `update` on the
    rollout's targets with the observations standardised in numpy (raw ones give others)."""
    config = small_pqn(normalize_rewards=False, epsilon_start=0.0, epsilon_end=0.0)
    parts = pqn.make_parts(config)
    state = pqn.init(jax.random.key(0), config)
    state = state.replace(normalizer=normalize.Normalizer(STATS, None))
    new_state, _ = jax.jit(lambda s: pqn.iterate(s, config, parts))(state)
    _, rollout_key, update_key = jax.random.split(state.rng, 3)
    _, transitions, _, targets = pqn.collect(rollout_key, state.params, state.runner, 0.0, config,
                                             parts, state.normalizer)
    standardised = jnp.asarray(numpy_standardise(transitions.obs, STATS.mean, STATS.var), jnp.float32)
    q_values = parts.network.apply(state.params, standardised)
    chex.assert_trees_all_equal(transitions.action, jnp.argmax(q_values, axis=-1).astype(jnp.int32))
    # the targets bootstrap from max Q at the standardised next observations
    next_standardised = jnp.asarray(numpy_standardise(transitions.next_obs, STATS.mean, STATS.var), jnp.float32)
    next_max_q = jnp.max(parts.network.apply(state.params, next_standardised), axis=-1)
    expected = q_lambda_returns(transitions.reward * 0.1, transitions.terminated, transitions.truncated,
                                next_max_q, 0.9, config.q_lambda)
    chex.assert_trees_all_close(targets, expected, rtol=1e-5)

    def updated(obs):
        batch = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]),
                             pqn.Batch(obs, transitions.action, targets))
        learner = pqn.Learner(state.params, state.opt_state, jnp.ones((), bool))
        return jax.jit(lambda b: pqn.update(update_key, learner, b, config, parts)[0].params)(batch)

    chex.assert_trees_all_close(new_state.params, updated(standardised), rtol=1e-5, atol=1e-7)
    raw = updated(transitions.obs)
    assert not all(np.allclose(a, b) for a, b in zip(jax.tree.leaves(raw), jax.tree.leaves(new_state.params)))


@pytest.mark.parametrize("module", [dqn, pqn], ids=["dqn", "pqn"])
def test_q_learning_act_standardises_by_the_frozen_statistics_and_evaluate_depends_on_them(module):
    """act = act without normalisation on numpy-standardised observations; statistics moved far
    from the data change the greedy actions and the evaluation; evaluating leaves them alone."""
    config = small_dqn(normalize_rewards=False) if module is dqn else small_pqn(normalize_rewards=False)
    state = module.init(jax.random.key(2), config)
    state = state.replace(normalizer=normalize.Normalizer(STATS, None))
    obs = jax.random.normal(jax.random.key(3), (64, 4)) * 0.3
    plain = dataclasses.replace(config, normalize_observations=False)
    plain_state = state.replace(normalizer=normalize.OFF)
    key = jax.random.key(4)
    on_standardised = module.act(plain, plain_state, jnp.asarray(numpy_standardise(obs, STATS.mean, STATS.var), obs.dtype), key)
    assert not np.array_equal(module.act(plain, plain_state, obs, key), on_standardised)  # it can tell
    chex.assert_trees_all_equal(module.act(config, state, obs, key), on_standardised)
    # statistics far to either side clip every input to +-10: (untrained) constant actions
    low, high = (state.replace(normalizer=normalize.Normalizer(STATS._replace(mean=STATS.mean + shift), None))
                 for shift in (5.0, -5.0))
    assert not np.array_equal(module.act(config, low, obs, key), module.act(config, high, obs, key))
    before = jax.tree.map(np.asarray, low.normalizer)
    evaluate = jax.jit(module.evaluate, static_argnums=(1, 3))
    assert not np.array_equal(evaluate(jax.random.key(5), config, low, 4), evaluate(jax.random.key(5), config, high, 4))
    chex.assert_trees_all_equal(jax.tree.map(np.asarray, low.normalizer), before)
