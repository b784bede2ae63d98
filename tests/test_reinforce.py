"""REINFORCE: the estimator against analytic gradients, Monte-Carlo masking, the baseline's
variance reduction, the divergence rule, determinism, seeding, validation and chunked runs."""

from __future__ import annotations

import dataclasses
import functools

import chex
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct
from gymnax.environments import environment, spaces

import rljax
from rljax import reinforce
from rljax.core.config import stack
from rljax.core.networks import PolicyNetwork
from rljax.core.policies import Categorical


# --- probe environments (gymnax 1.0 API, registered under ids of their own) -------------------


@struct.dataclass
class ProbeState(environment.EnvState):
    obs: jax.Array
    length: jax.Array  # steps this episode will last (CountdownEnv)


@struct.dataclass
class ProbeParams(environment.EnvParams):
    max_steps_in_episode: int = 1


class _Probe(environment.Environment):
    obs_dim = 1
    max_steps = 1

    @property
    def default_params(self) -> ProbeParams:
        return ProbeParams(max_steps_in_episode=self.max_steps)

    @property
    def num_actions(self) -> int:
        return 2

    def action_space(self, params=None):
        return spaces.Discrete(2)

    def observation_space(self, params=None):
        return spaces.Box(-jnp.inf, jnp.inf, (self.obs_dim,), jnp.float32)


class BanditEnv(_Probe):
    """One step from a constant observation; action 0 pays `rewards[0]`, action 1 `rewards[1]`."""

    rewards = (1.0, 0.0)

    def reset_env(self, key, params):
        state = ProbeState(time=jnp.zeros((), jnp.int32), obs=jnp.ones((1,)), length=jnp.ones((), jnp.int32))
        return state.obs, state

    def step_env(self, key, state, action, params):
        reward = jnp.where(action == 0, self.rewards[0], self.rewards[1]).astype(jnp.float32)
        state = state.replace(time=state.time + 1)
        return state.obs, state, reward, jnp.array(True), {}


class HugeRewardBanditEnv(BanditEnv):
    """Returns near float32's range: an SGD step of 1e3 overflows, one of 0.01 does not."""

    rewards = (1e37, 0.0)


class CountdownEnv(_Probe):
    """Reward 1 per step; an episode terminates after L ~ U{1..6} steps, cut at 5 (L = 6)."""

    max_steps = 5

    def reset_env(self, key, params):
        length = jax.random.randint(key, (), 1, 7)
        state = ProbeState(time=jnp.zeros((), jnp.int32), obs=jnp.ones((1,)), length=length)
        return state.obs, state

    def step_env(self, key, state, action, params):
        state = state.replace(time=state.time + 1)
        terminated = state.time >= state.length
        return state.obs, state, jnp.ones((), jnp.float32), terminated, {}


class OffsetBanditEnv(_Probe):
    """One step; obs s = +-1 at random; reward 10 + 5 s + [action == 0]: mostly offset, a
    little signal, so a state-value baseline removes most of the return's variance."""

    def reset_env(self, key, params):
        s = jnp.where(jax.random.bernoulli(key), 1.0, -1.0)
        state = ProbeState(time=jnp.zeros((), jnp.int32), obs=s[None], length=jnp.ones((), jnp.int32))
        return state.obs, state

    def step_env(self, key, state, action, params):
        reward = (10.0 + 5.0 * state.obs[0] + (action == 0)).astype(jnp.float32)
        state = state.replace(time=state.time + 1)
        return state.obs, state, reward, jnp.array(True), {}


for _id, _cls in {
    "probe/Bandit-v0": BanditEnv,
    "probe/HugeRewardBandit-v0": HugeRewardBanditEnv,
    "probe/Countdown-v0": CountdownEnv,
    "probe/OffsetBandit-v0": OffsetBanditEnv,
}.items():
    rljax.envs.register(_id, _cls)


def tiny(env_id="CartPole-v1", iterations=3, **kwargs) -> reinforce.Config:
    num_envs = kwargs.pop("num_envs", 2)
    steps = rljax.make(env_id)[1].max_steps_in_episode
    return reinforce.Config(
        env_id=env_id,
        num_envs=num_envs,
        total_timesteps=num_envs * steps * iterations,
        policy_hidden=(8,),
        value_hidden=(8,),
        **kwargs,
    )


# One small run shared by the run-level tests, so they compile `train`/`run` once each.
SMALL = tiny("probe/Countdown-v0", iterations=4, num_envs=4, baseline="value")
train_jit = jax.jit(reinforce.train, static_argnums=1)
run_jit = jax.jit(reinforce.run, static_argnums=(1, 2))


def policy_gradient(key, config, params, weights_fn):
    """The batch estimator's gradient (ascent direction) for the given choice of weights."""
    env, env_params = rljax.make(config.env_id)
    net = PolicyNetwork(env.num_actions, config.policy_hidden)

    @jax.jit  # one program, not one small compile per operation
    def estimate(key, params):
        batch = reinforce.collect_episodes(key, config, params, env, env_params)

        def loss(p):
            log_probs = Categorical(env.num_actions).log_prob(net.apply(p, batch.obs), batch.action)
            return reinforce.policy_gradient_loss(
                log_probs, weights_fn(batch), batch.mask, config.gamma, config.discount_weighting
            )

        return jax.tree.map(jnp.negative, jax.grad(loss)(params))

    return estimate(key, params)


# --- the estimator ----------------------------------------------------------------------------


def test_expected_gradient_matches_analytic_softmax_bandit():
    config = tiny("probe/Bandit-v0", num_envs=8192, gamma=1.0, baseline="none",
                  normalize_returns=False)
    state = reinforce.init(jax.random.key(0), config)
    params = state.params["policy"]
    net = PolicyNetwork(2, config.policy_hidden)
    # Move the policy off 50/50 so both gradient components are non-trivial.
    params = jax.tree.map(lambda x: x + 0.3, params)
    obs = jnp.ones((1,))
    logits, pullback = jax.vjp(lambda p: net.apply(p, obs), params)
    pi = jax.nn.softmax(logits)
    r = jnp.array(BanditEnv.rewards)
    # J = sum_a pi(a) r(a)  =>  dJ/dlogits = pi * (r - pi . r)
    (analytic,) = pullback(pi * (r - jnp.dot(pi, r)))
    estimate = policy_gradient(jax.random.key(1), config, params, lambda b: b.returns)
    flat_a, _ = jax.flatten_util.ravel_pytree(analytic)
    flat_e, _ = jax.flatten_util.ravel_pytree(estimate)
    # per-sample std of each component is at most |component| scale; 8192 samples -> ~1-2 %
    np.testing.assert_allclose(flat_e, flat_a, atol=0.04 * float(jnp.max(jnp.abs(flat_a))))
    cosine = jnp.dot(flat_a, flat_e) / (jnp.linalg.norm(flat_a) * jnp.linalg.norm(flat_e))
    assert cosine > 0.999


def test_loss_applies_the_textbook_discount_weighting():
    log_probs = jnp.array([[-1.0], [-2.0], [-3.0]])
    weights = jnp.array([[1.0], [1.0], [1.0]])
    mask = jnp.array([[True], [True], [True]])
    with_factor = reinforce.policy_gradient_loss(log_probs, weights, mask, 0.5, True)
    without = reinforce.policy_gradient_loss(log_probs, weights, mask, 0.5, False)
    np.testing.assert_allclose(with_factor, 1.0 + 0.5 * 2.0 + 0.25 * 3.0)
    np.testing.assert_allclose(without, 6.0)


def test_loss_averages_over_episodes_and_ignores_masked_steps_by_hand():
    # Two episodes; episode 1 ended after one step, so its t = 1 entry is masked out.
    log_probs = jnp.array([[-1.0, -2.0], [-3.0, -4.0]])
    weights = jnp.array([[1.0, 2.0], [3.0, 4.0]])
    mask = jnp.array([[True, True], [True, False]])
    # L = -(1/2) [1·1·(-1) + 1·2·(-2) + 0.5·3·(-3)] = 4.75; without gamma^t: -(1/2)(-1 - 4 - 9) = 7
    loss = reinforce.policy_gradient_loss(log_probs, weights, mask, 0.5, True)
    np.testing.assert_allclose(loss, 4.75, rtol=1e-6)
    plain = reinforce.policy_gradient_loss(log_probs, weights, mask, 0.5, False)
    np.testing.assert_allclose(plain, 7.0, rtol=1e-6)
    # dL/d log_probs = -(1/N) mask gamma^t w; the weights are held constant
    grad_log_probs, grad_weights = jax.grad(reinforce.policy_gradient_loss, argnums=(0, 1))(
        log_probs, weights, mask, 0.5, True
    )
    np.testing.assert_allclose(grad_log_probs, [[-0.5, -1.0], [-0.75, 0.0]], rtol=1e-6)
    np.testing.assert_array_equal(grad_weights, np.zeros((2, 2)))


def test_steps_after_termination_are_masked():
    config = tiny("probe/Countdown-v0", num_envs=64, gamma=0.9)
    env, env_params = rljax.make(config.env_id)
    params = reinforce.init(jax.random.key(0), config).params["policy"]
    batch = reinforce.collect_episodes(jax.random.key(3), config, params, env, env_params)
    chex.assert_shape(batch.mask, (5, 64))
    lengths = np.asarray(batch.episode_length)
    assert set(lengths) == {1, 2, 3, 4, 5}  # L = 6 is cut at 5
    expected_mask = np.arange(5)[:, None] < lengths[None, :]
    np.testing.assert_array_equal(batch.mask, expected_mask)
    np.testing.assert_array_equal(batch.episode_return, lengths.astype(np.float32))
    # the auto-reset continuation after an episode's end contributes nothing to the loss
    log_probs = jnp.where(batch.mask, -0.5, 1e6)
    loss = reinforce.policy_gradient_loss(log_probs, batch.returns, batch.mask, 0.9, True)
    clean = reinforce.policy_gradient_loss(
        jnp.full_like(log_probs, -0.5), jnp.where(batch.mask, batch.returns, 0.0),
        batch.mask, 0.9, True,
    )
    np.testing.assert_allclose(loss, clean, rtol=1e-6)


def test_env_steps_count_only_real_unmasked_steps():
    config = SMALL
    state, metrics = train_jit(jax.random.key(0), config)
    assert int(metrics["env_steps"][-1]) < config.total_timesteps
    increments = np.diff(np.concatenate([[0], np.asarray(metrics["env_steps"])]))
    # reward 1 per step, so an episode's return is its length
    np.testing.assert_array_equal(increments, np.asarray(metrics["episode_returns"]).sum(axis=1))
    assert int(state.env_steps) == int(metrics["env_steps"][-1])


def test_returns_to_go_are_discounted_and_the_time_limit_cut_does_not_bootstrap():
    gamma = 0.9
    config = tiny("probe/Countdown-v0", num_envs=64, gamma=gamma)
    env, env_params = rljax.make(config.env_id)
    params = reinforce.init(jax.random.key(0), config).params["policy"]
    batch = reinforce.collect_episodes(jax.random.key(4), config, params, env, env_params)
    lengths = np.asarray(batch.episode_length)
    t = np.arange(5)[:, None]
    remaining = lengths[None, :] - t  # rewards still to come, the current one included
    expected = (1 - gamma**remaining) / (1 - gamma)
    mask = np.asarray(batch.mask)
    np.testing.assert_allclose(np.asarray(batch.returns)[mask], expected[mask], rtol=1e-6)


def test_bootstrapped_returns_add_the_discounted_final_value_only_where_the_limit_cut():
    returns = jnp.array([[3.0, 1.0], [2.0, 1.0], [1.0, 1.0]])  # [T=3, N=2]
    out = rljax.core.returns.bootstrapped_returns(
        returns, jnp.array([True, False]), jnp.array([2.0, 5.0]), 0.5
    )
    # column 0: + 0.5^(3-t) * 2 = 0.25, 0.5, 1.0; column 1 was not cut: unchanged
    np.testing.assert_allclose(np.asarray(out), [[3.25, 1.0], [2.5, 1.0], [2.0, 1.0]])


@pytest.mark.parametrize("bootstrap", [True, False])
def test_baseline_is_fit_to_returns_completed_from_v_only_at_a_time_limit_cut(bootstrap):
    """Countdown: episodes of L ~ U{1..6} steps, cut at 5. L = 6 is cut by the limit (G_t gets
    gamma^(5-t) V(final obs)); L = 5 terminates at the limit's step and must not bootstrap.
    The value loss is recomputed here from the closed-form returns and V applied by hand."""
    gamma = 0.9
    config = tiny("probe/Countdown-v0", num_envs=64, gamma=gamma, baseline="value",
                  normalize_returns=False, bootstrap_truncation=bootstrap)
    env, env_params = rljax.make(config.env_id)

    @jax.jit
    def first_episodes():
        state = reinforce.init(jax.random.key(0), config)
        batch = reinforce.collect_episodes(jax.random.key(4), config, state.params["policy"], env,
                                           env_params)
        return state, batch, reinforce.loss_gradients(state.params, batch, config, env, env_params)

    state, batch, grads = first_episodes()
    lengths = np.asarray(batch.episode_length)
    reached = np.asarray(batch.reached_limit)
    assert reached.any() and (~reached & (lengths == 5)).any()  # both kinds of length-5 episode
    assert np.all(lengths[reached] == 5)
    value_net = rljax.core.networks.ValueNetwork(config.value_hidden, config.activation)
    v = float(value_net.apply(state.params["value"], jnp.ones((1,))))  # every obs is [1.0]
    t = np.arange(5)[:, None]
    remaining = lengths[None, :] - t
    expected = (1 - gamma**remaining) / (1 - gamma)
    if bootstrap:
        expected = expected + np.where(reached[None, :], gamma ** (5 - t) * v, 0.0)
    mask = np.asarray(batch.mask)
    expected_loss = np.sum(np.where(mask, (v - expected) ** 2, 0.0)) / mask.sum()
    assert float(grads.value_loss) == pytest.approx(expected_loss, rel=1e-5)


def test_value_baseline_reduces_gradient_variance():
    """The variance of REINFORCE's own update direction (`loss_gradients`, the code `train`
    runs), with the learned baseline against without it, on the same trained networks."""
    base = dict(num_envs=16, gamma=1.0, normalize_returns=False)
    # fit the baseline with a policy step too small to move the policy
    config = tiny("probe/OffsetBandit-v0", iterations=300, baseline="value", optimizer="sgd",
                  learning_rate=1e-9, value_learning_rate=1e-1, **base)
    plain_config = dataclasses.replace(config, baseline="none")
    state, metrics = jax.jit(reinforce.train, static_argnums=1)(jax.random.key(0), config)
    assert float(metrics["value_loss"][-1]) < 1.0  # V(s) ~ 10.5 + 5 s; raw variance ~ 25
    env, env_params = rljax.make(config.env_id)

    def both(key):
        flat = lambda g: jax.flatten_util.ravel_pytree(g)[0]  # noqa: E731
        batch = reinforce.collect_episodes(key, config, state.params["policy"], env, env_params)
        plain = reinforce.loss_gradients(state.params, batch, plain_config, env, env_params)
        baselined = reinforce.loss_gradients(state.params, batch, config, env, env_params)
        return flat(plain.policy_grads), flat(baselined.policy_grads)

    plain_grads, baselined_grads = jax.jit(jax.vmap(both))(jax.random.split(jax.random.key(1), 128))
    plain = float(jnp.sum(jnp.var(plain_grads, axis=0)))
    with_baseline = float(jnp.sum(jnp.var(baselined_grads, axis=0)))
    assert with_baseline < 0.05 * plain, (with_baseline, plain)


# --- training-run properties ------------------------------------------------------------------


@pytest.mark.timeout(120)
def test_divergence_is_flagged_and_isolated_in_a_stacked_sweep():
    def sweep(lrs):
        configs = [tiny("probe/HugeRewardBandit-v0", iterations=4, num_envs=4, optimizer="sgd",
                        baseline="none", normalize_returns=False, learning_rate=lr)
                   for lr in lrs]
        return jax.jit(jax.vmap(reinforce.train, in_axes=(None, 0)))(
            jax.random.key(0), stack(configs)
        )

    state, metrics = sweep([0.01, 1e3])
    _, reference = sweep([0.01, 0.01])
    assert bool(metrics["diverged"][1, -1]) and not bool(metrics["diverged"][0, -1])
    assert rljax.core.training.all_finite(jax.tree.map(lambda x: x[1], state.params))
    first = lambda tree: jax.tree.map(lambda x: x[0], tree)  # noqa: E731
    chex.assert_trees_all_equal(first(metrics), first(reference))


def test_same_key_gives_bitwise_same_run():
    _, first = train_jit(jax.random.key(7), SMALL)
    _, second = train_jit(jax.random.key(7), SMALL)
    chex.assert_trees_all_equal(first, second)


def test_vmapped_seeds_give_different_runs():
    keys = jax.random.split(jax.random.key(0), 4)
    state, metrics = jax.jit(jax.vmap(reinforce.train, in_axes=(0, None)), static_argnums=1)(
        keys, SMALL
    )
    returns = np.asarray(metrics["episode_returns"])  # [seeds, iterations, envs]
    assert len({tuple(r.ravel()) for r in returns}) == 4
    kernels = jax.tree.leaves(state.params["policy"])[0]
    assert not np.allclose(kernels[0], kernels[1])


@pytest.mark.bitwise_across_programs
def test_two_chunks_equal_one_run_bitwise():
    config = SMALL
    start = reinforce.init(jax.random.key(3), config)
    whole_state, whole = run_jit(start, config, 4)
    middle, first = run_jit(start, config, 2)
    end_state, second = run_jit(middle, config, 2)
    chex.assert_trees_all_equal(whole_state, end_state)
    chex.assert_trees_all_equal(whole, jax.tree.map(lambda a, b: jnp.concatenate([a, b]),
                                                    first, second))
    assert int(end_state.iteration) == 4


def test_metrics_have_an_entry_per_iteration_and_progress_sees_them():
    config = tiny("probe/Bandit-v0", iterations=3)
    seen = []
    state, metrics = reinforce.train(jax.random.key(0), config, progress=seen.append)
    jax.effects_barrier()
    for name in ("env_steps", "episode_return", "episode_length", "policy_loss", "value_loss",
                 "entropy", "diverged", "learning_rate"):
        chex.assert_shape(metrics[name], (3,))
    chex.assert_shape(metrics["episode_returns"], (3, 2))
    assert len(seen) == 3 and "episode_returns" not in seen[0]
    np.testing.assert_array_equal(metrics["env_steps"], [2, 4, 6])


def test_learning_rate_sweep_runs_under_vmap_and_bandit_is_learned():
    configs = [tiny("probe/Bandit-v0", iterations=60, num_envs=16, learning_rate=lr)
               for lr in (1e-2, 3e-2)]
    stacked = stack(configs)
    state, metrics = jax.jit(jax.vmap(reinforce.train, in_axes=(None, 0)))(
        jax.random.key(0), stacked
    )
    assert np.all(np.asarray(metrics["episode_return"][:, -5:]) > 0.9)
    returns = jax.vmap(lambda s: reinforce.evaluate(jax.random.key(1), configs[0], s, 8))(state)
    np.testing.assert_array_equal(returns, 1.0)


def test_evaluate_returns_complete_episode_returns():
    config = tiny("CartPole-v1", iterations=1)
    state = reinforce.init(jax.random.key(0), config)
    returns = jax.jit(reinforce.evaluate, static_argnums=(1, 3, 4))(
        jax.random.key(1), config, state, 6, False
    )
    chex.assert_shape(returns, (6,))
    # complete CartPole episodes of an untrained policy: +1 per step, so whole numbers; at
    # least 8 (the fastest a constant push drops the pole, Gymnasium); under the 500 limit;
    # and sampled actions make the six episodes differ
    returns = np.asarray(returns)
    np.testing.assert_array_equal(returns, np.round(returns))
    assert (returns >= 8).all() and (returns < 500).all(), returns
    assert len(np.unique(returns)) > 1


# --- validation -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "field, value",
    [
        ("baseline", "sometimes"),
        ("optimizer", "rmsprop"),
        ("env_id", "NoSuchEnv-v0"),
        ("num_envs", 0),
        ("total_timesteps", 100),  # below one update of 2 x 500 slots
        ("learning_rate", -1.0),
        ("value_learning_rate", 0.0),
        ("gamma", 1.5),
        ("gamma", 0.0),
        ("policy_hidden", ()),
        ("normalize_returns", "yes"),
        ("discount_weighting", 1),
        ("bootstrap_truncation", "yes"),
    ],
)
def test_invalid_config_raises_naming_the_field(field, value):
    kwargs = {"num_envs": 2, "total_timesteps": 10_000, field: value}
    with pytest.raises(ValueError, match=field):
        reinforce.Config(**kwargs)


def test_defaults_are_valid_and_derived_counts_follow():
    config = reinforce.Config()
    assert config.steps_per_iteration == config.num_envs * 500
    assert config.num_iterations == config.total_timesteps // config.steps_per_iteration


def test_entropy_bonus_adds_minus_ent_coef_times_the_entropy_sum_per_episode_to_the_gradient():
    """grad(with ent_coef c) = grad(c = 0) - c * grad[(1/N) sum_tn mask_tn H_tn], H computed
    here from the softmax by hand (-sum p log p), never by the head under test."""
    config = tiny("CartPole-v1", num_envs=3, baseline="value", ent_coef=0.0)
    env, env_params = rljax.make(config.env_id)
    state = reinforce.init(jax.random.key(0), config)
    # jitted: one program each, not one small compile per operation
    @jax.jit
    def collect(key, policy):
        return reinforce.collect_episodes(key, config, policy, env, env_params)

    @functools.partial(jax.jit, static_argnums=2)
    def gradients(params, batch, config):
        return reinforce.loss_gradients(params, batch, config, env, env_params)

    batch = collect(jax.random.key(1), state.params["policy"])
    coef = 0.37
    plain = gradients(state.params, batch, config)
    bonus = gradients(state.params, batch, dataclasses.replace(config, ent_coef=coef))
    net = PolicyNetwork(env.num_actions, config.policy_hidden)

    def entropy_per_episode(params):
        logits = net.apply(params, batch.obs)
        p = jax.nn.softmax(logits.astype(jnp.float64) if logits.dtype == jnp.float64 else logits)
        entropy = -jnp.sum(p * jnp.log(p), axis=-1)
        return jnp.sum(jnp.where(batch.mask, entropy, 0.0)) / config.num_envs

    entropy_grads = jax.grad(entropy_per_episode)(state.params["policy"])
    expected = jax.tree.map(lambda g, h: g - coef * h, plain.policy_grads, entropy_grads)
    chex.assert_trees_all_close(bonus.policy_grads, expected, rtol=1e-4, atol=1e-6)
    assert float(bonus.policy_loss) == pytest.approx(float(plain.policy_loss))  # L reported alone
    chex.assert_trees_all_equal(bonus.value_grads, plain.value_grads)
    with pytest.raises(ValueError, match="ent_coef"):
        dataclasses.replace(config, ent_coef=-0.1)


def test_a_config_saved_before_the_new_fields_loads_as_the_program_it_ran():
    """Run folders and checkpoints written before `ent_coef` and `bootstrap_truncation` existed
    ran without the bonus and the bootstrap; loading them must not switch today's defaults on."""
    from rljax.core.config import from_dict, to_dict

    saved = to_dict(reinforce.Config(num_envs=8))
    del saved["ent_coef"], saved["bootstrap_truncation"]
    old = from_dict(reinforce.Config, saved)
    assert (old.ent_coef, old.bootstrap_truncation, old.num_envs) == (0.0, False, 8)
    current = reinforce.Config(ent_coef=0.02)
    assert from_dict(reinforce.Config, to_dict(current)) == current  # named fields win
    assert (reinforce.Config().ent_coef, reinforce.Config().bootstrap_truncation) == (0.01, True)


def test_final_obs_is_the_observation_after_the_cut_and_every_cut_is_reached_limit():
    """Probe-TimeLimit-v0: obs = time / 3, never terminates, cut at step 3. The bootstrap must
    see the observation reached by the last step (3/3 = 1), not the one it acted in (2/3)."""
    import probe_envs  # noqa: F401  (registers the Probe-* environments)

    config = tiny("Probe-TimeLimit-v0", num_envs=4, baseline="value")
    env, env_params = rljax.make(config.env_id)
    params = reinforce.init(jax.random.key(0), config).params["policy"]
    batch = reinforce.collect_episodes(jax.random.key(1), config, params, env, env_params)
    chex.assert_shape(batch.final_obs, (4, 1))
    np.testing.assert_allclose(np.asarray(batch.final_obs), 1.0)
    np.testing.assert_allclose(np.asarray(batch.obs)[:, 0, 0], [0.0, 1 / 3, 2 / 3], rtol=1e-6)
    assert np.asarray(batch.reached_limit).all()
