"""PPO: the loss pieces against hand-computed numbers, truncation end to end, probe environments,
and the algorithm contract (determinism, seeds, sweeps, divergence, chunking, callbacks)."""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import probe_envs  # noqa: F401  (registers the Probe-* environments)
from rljax.algos import ppo
from rljax.core.policies import Categorical
from rljax.core.config import stack

pytestmark = pytest.mark.xdist_group("ppo")  # one worker runs its module fixtures

# A tiny CartPole run shared by the contract tests, so each program compiles once.
SMALL = ppo.Config(
    env_id="CartPole-v1",
    num_envs=2,
    num_steps=16,
    update_epochs=2,
    num_minibatches=2,
    total_timesteps=2 * 16 * 4,
    actor_hidden=(16, 16),
    critic_hidden=(16, 16),
)
train_jit = jax.jit(ppo.train, static_argnames=("progress",))
run_jit = jax.jit(ppo.run, static_argnums=(2,), static_argnames=("progress",))
seeds_jit = jax.jit(jax.vmap(ppo.train, in_axes=(0, None)))
sweep_jit = jax.jit(jax.vmap(ppo.train, in_axes=(None, 0)))


def as_numpy(tree):
    def convert(x):
        if jnp.issubdtype(x.dtype, jax.dtypes.prng_key):
            x = jax.random.key_data(x)
        return np.asarray(x)

    return jax.tree.map(convert, tree)


def assert_trees_bitwise_equal(a, b):
    chex.assert_trees_all_equal(as_numpy(a), as_numpy(b))


# ---------------------------------------------------------------------------------------------
# Loss pieces
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "ratio, advantage, expected",
    [
        # A > 0: the ratio is capped at 1 + eps from above, never from below.
        (0.5, 2.0, 1.0),  # r < 1 - eps: unclipped r·A (pessimistic term)
        (0.9, 2.0, 1.8),  # inside: r·A
        (1.0, 2.0, 2.0),
        (1.1, 2.0, 2.2),
        (1.5, 2.0, 2.4),  # r > 1 + eps: (1 + eps)·A, no incentive to grow r further
        # A < 0: the ratio is capped at 1 - eps from below, never from above.
        (0.5, -2.0, -1.6),  # r < 1 - eps: (1 - eps)·A, no incentive to shrink r further
        (0.9, -2.0, -1.8),
        (1.0, -2.0, -2.0),
        (1.1, -2.0, -2.2),
        (1.5, -2.0, -3.0),  # r > 1 + eps: unclipped r·A (pessimistic term)
    ],
)
def test_clipped_surrogate_matches_the_problem_set_table(ratio, advantage, expected):
    value = ppo.clipped_surrogate(jnp.float32(ratio), jnp.float32(advantage), 0.2)
    np.testing.assert_allclose(value, expected, rtol=1e-6)
    simplified = min(ratio, 1.2) * advantage if advantage >= 0 else max(ratio, 0.8) * advantage
    np.testing.assert_allclose(value, simplified, rtol=1e-6)


def test_clipped_surrogate_gradient_vanishes_only_where_clipping_helps():
    grad = jax.grad(lambda r, a: ppo.clipped_surrogate(r, a, 0.2))
    assert grad(1.5, 2.0) == 0.0  # A > 0, r beyond 1 + eps: no push to increase r
    assert grad(0.5, 2.0) == 2.0  # A > 0, r below 1 - eps: still pushed back up
    assert grad(0.5, -2.0) == 0.0  # A < 0, r below 1 - eps: no push to decrease r
    assert grad(1.5, -2.0) == -2.0  # A < 0, r beyond 1 + eps: still pushed back down


def test_importance_weighted_surrogate_is_ratio_times_advantage():
    np.testing.assert_allclose(ppo.importance_weighted_surrogate(jnp.float32(1.5), -2.0), -3.0)


@pytest.mark.parametrize(
    "kl, expected_beta",
    [(0.001, 0.5), (0.0066, 0.5), (0.01, 1.0), (0.0149, 1.0), (0.0151, 2.0), (1.0, 2.0)],
)
def test_kl_penalty_beta_halves_below_and_doubles_above_the_target_band(kl, expected_beta):
    beta = ppo.kl_penalty_update(jnp.float32(1.0), jnp.float32(kl), 0.01)
    np.testing.assert_allclose(beta, expected_beta)


def test_kl_penalty_beta_stays_put_exactly_on_the_edges_of_the_band():
    # kl_target = 1.5 * 2^-7: both edges, target / 1.5 = 2^-7 and target * 1.5, are exact floats,
    # and the rule's inequalities are strict, so a KL on an edge leaves beta unchanged.
    target = 1.5 * 2.0**-7
    for kl in (2.0**-7, target * 1.5):
        assert float(ppo.kl_penalty_update(jnp.float32(1.0), jnp.float32(kl), target)) == 1.0


def test_value_loss_takes_the_larger_of_clipped_and_unclipped_errors():
    values, old, targets = jnp.array([1.5, 0.0]), jnp.array([1.0, 0.0]), jnp.array([2.0, 0.1])
    # first: V moved 0.5 from V_old, clipped to 1.2: max(0.25, 0.64); second: max(0.01, 0.01)
    loss = ppo.value_loss(values, old, targets, 0.2, clip=True)
    np.testing.assert_allclose(loss, 0.5 * (0.64 + 0.01) / 2, rtol=1e-6)
    unclipped = ppo.value_loss(values, old, targets, 0.2, clip=False)
    np.testing.assert_allclose(unclipped, 0.5 * (0.25 + 0.01) / 2, rtol=1e-6)


def test_value_loss_clips_a_move_down_and_leaves_a_move_inside_the_band():
    values, old = jnp.array([0.2, 1.1, 3.0]), jnp.array([1.0, 1.0, 2.0])
    targets = jnp.array([0.0, 1.0, 0.0])
    # moved -0.8 -> V_clip 0.8: max(0.04, 0.64); moved 0.1 (inside): 0.01;
    # moved +1.0 -> V_clip 2.2: max(9.0, 4.84)
    loss = ppo.value_loss(values, old, targets, 0.2, clip=True)
    np.testing.assert_allclose(loss, 0.5 * (0.64 + 0.01 + 9.0) / 3, rtol=1e-5)


def test_reward_scale_scales_the_rewards_gae_sees_and_nothing_else():
    """Probe-ConstantReward-v0 pays 1 and terminates: every target is the scaled reward (no
    bootstrap), 0.1 with reward_scale 0.1; the transitions keep the env's reward of 1."""
    config = ppo.Config(
        env_id="Probe-ConstantReward-v0", num_envs=2, num_steps=4, num_minibatches=1,
        total_timesteps=8, reward_scale=0.1,
    )
    parts = ppo.make_parts(config)

    @jax.jit
    def first_rollout():
        state = ppo.init(jax.random.key(0), config)
        return ppo.collect(state.rng, state.params, state.runner, config, parts)

    _, transitions, _, advantages, targets = first_rollout()
    np.testing.assert_allclose(targets, 0.1, rtol=1e-6)
    np.testing.assert_allclose(advantages, 0.1 - np.asarray(transitions.extras["value"]), rtol=1e-5,
                               atol=1e-7)
    np.testing.assert_array_equal(np.asarray(transitions.reward), 1.0)
    for bad in (0.0, -1.0, True, "2"):
        with pytest.raises(ValueError, match="reward_scale"):
            dataclasses.replace(config, reward_scale=bad)


# ---------------------------------------------------------------------------------------------
# Truncation, end to end through the rollout and GAE
# ---------------------------------------------------------------------------------------------


def test_truncation_bootstraps_from_final_observation():
    config = ppo.Config(
        env_id="Probe-TimeLimit-v0", num_envs=1, num_steps=8, num_minibatches=1,
        total_timesteps=8, gamma=0.9, gae_lambda=0.8,
    )
    state = ppo.init(jax.random.key(0), config)
    parts = ppo.make_parts(config)
    _, transitions, _, _, targets = jax.jit(
        lambda s: ppo.collect(s.rng, s.params, s.runner, config, parts)
    )(state)
    truncated = np.asarray(transitions.truncated[:, 0])
    assert truncated.tolist() == [False, False, True] * 2 + [False, False]
    assert not np.asarray(transitions.terminated).any()
    # The final observation (time 3 / 3 = 1.0), not the reset observation (0.0), is bootstrapped.
    np.testing.assert_allclose(np.asarray(transitions.next_obs[truncated, 0, 0]), 1.0)
    v_final = parts.network.apply(state.params, jnp.ones((1,)), method=ppo.ActorCritic.value)
    np.testing.assert_allclose(targets[truncated, 0], 1.0 + 0.9 * v_final, rtol=1e-5)


def test_termination_does_not_bootstrap():
    config = ppo.Config(
        env_id="Probe-ConstantReward-v0", num_envs=2, num_steps=4, num_minibatches=1,
        total_timesteps=8,
    )
    state = ppo.init(jax.random.key(0), config)
    parts = ppo.make_parts(config)
    _, transitions, _, _, targets = ppo.collect(state.rng, state.params, state.runner, config, parts)
    assert np.asarray(transitions.terminated).all()
    np.testing.assert_allclose(targets, 1.0, rtol=1e-6)


# ---------------------------------------------------------------------------------------------
# Probe environments: a tiny PPO must solve each in seconds
# ---------------------------------------------------------------------------------------------


def probe_config(env_id: str, iterations: int = 25, **overrides) -> ppo.Config:
    fields = dict(
        env_id=env_id, num_envs=8, num_steps=8, update_epochs=4, num_minibatches=2,
        total_timesteps=64 * iterations, learning_rate=3e-3, anneal_lr=False,
        actor_hidden=(16,), critic_hidden=(16,), gamma=0.9,
    )
    fields.update(overrides)
    return ppo.Config(**fields)


def values_of(config, state, obs):
    parts = ppo.make_parts(config)
    return np.asarray(parts.network.apply(state.params, jnp.asarray(obs), method=ppo.ActorCritic.value))


def policy_of(config, state, obs):
    parts = ppo.make_parts(config)
    logits = parts.network.apply(state.params, jnp.asarray(obs), method=ppo.ActorCritic.logits)
    return np.asarray(jax.nn.softmax(logits))


@pytest.mark.timeout(120)
def test_probe_constant_reward_learns_its_value():
    config = probe_config("Probe-ConstantReward-v0")
    state, metrics = train_jit(jax.random.key(0), config)
    np.testing.assert_allclose(values_of(config, state, [[0.0]]), [1.0], atol=0.1)
    assert not metrics["diverged"].any()


@pytest.mark.timeout(120)
def test_probe_observation_reward_learns_an_observation_dependent_value():
    config = probe_config("Probe-ObservationReward-v0")
    state, _ = train_jit(jax.random.key(0), config)
    np.testing.assert_allclose(values_of(config, state, [[1.0], [-1.0]]), [1.0, -1.0], atol=0.15)


@pytest.mark.timeout(120)
def test_probe_action_reward_learns_the_rewarded_action():
    config = probe_config("Probe-ActionReward-v0")
    state, _ = train_jit(jax.random.key(0), config)
    assert policy_of(config, state, [[0.0]])[0, 1] > 0.9


@pytest.mark.timeout(120)
def test_probe_two_step_credit_assignment_reaches_the_earlier_action():
    config = probe_config("Probe-TwoStepCredit-v0", iterations=40)
    state, _ = train_jit(jax.random.key(0), config)
    assert policy_of(config, state, [[1.0, 0.0, 0.0]])[0, 1] > 0.9
    v = values_of(config, state, [[1.0, 0.0, 0.0], [0.0, 1.0, 1.0], [0.0, 1.0, 0.0]])
    np.testing.assert_allclose(v[:2], [0.9, 1.0], atol=0.15)  # V(s0) = gamma·1, V(s1 | a0=1) = 1


# ---------------------------------------------------------------------------------------------
# The contract
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_run():
    return train_jit(jax.random.key(0), SMALL)


def test_metrics_have_one_entry_per_iteration(small_run):
    _, metrics = small_run
    expected = {
        "env_steps", "episode_return", "episode_length", "policy_loss", "value_loss", "entropy",
        "approx_kl", "clip_fraction", "learning_rate", "kl_beta", "diverged", "episodes_completed",
    }
    assert expected <= set(metrics)
    for name in expected:
        chex.assert_shape(metrics[name], (SMALL.num_iterations,))
    np.testing.assert_array_equal(metrics["env_steps"], 32 * np.arange(1, 5))
    np.testing.assert_allclose(metrics["learning_rate"], 2.5e-4 * (1 - np.arange(4) / 4), rtol=1e-6)
    assert np.isfinite(np.asarray(metrics["value_loss"])).all()


def test_same_key_gives_bitwise_same_run(small_run):
    again = train_jit(jax.random.key(0), SMALL)
    assert_trees_bitwise_equal(small_run, again)


def test_train_works_unjitted():
    config = ppo.Config(
        num_envs=2, num_steps=4, update_epochs=1, num_minibatches=1, total_timesteps=8,
        actor_hidden=(8,), critic_hidden=(8,),
    )
    state, metrics = ppo.train(jax.random.key(0), config)
    assert int(state.iteration) == 1
    chex.assert_shape(metrics["episode_return"], (1,))


@pytest.fixture(scope="module")
def seed_sweep():
    keys = jax.random.split(jax.random.key(0), 2)
    return keys, seeds_jit(keys, SMALL)


def test_vmapped_seeds_give_different_runs(seed_sweep):
    _, (states, metrics) = seed_sweep
    assert not np.array_equal(metrics["policy_loss"][0], metrics["policy_loss"][1])
    first_layer = lambda p: np.asarray(jax.tree.leaves(p)[0])  # noqa: E731
    assert not np.array_equal(first_layer(states.params)[0], first_layer(states.params)[1])


member = lambda tree, i: jax.tree.map(lambda x: x[i], tree)  # noqa: E731


@pytest.fixture(scope="module")
def same_sweep():
    return sweep_jit(jax.random.key(0), stack([SMALL, SMALL]))


def test_vmapped_member_is_bitwise_independent_of_its_neighbours_learning_rate(same_sweep):
    mixed = sweep_jit(jax.random.key(0), stack([SMALL, dataclasses.replace(SMALL, learning_rate=1e3)]))
    assert_trees_bitwise_equal(member(mixed, 0), member(same_sweep, 0))
    # 1e3 is a ruinous but finite run: Adam and the gradient-norm clip bound each step by
    # about the learning rate, so nothing overflows and it is (correctly) not flagged.
    assert np.isfinite(np.asarray(mixed[1]["value_loss"][1])).all()


def test_divergent_member_is_flagged_keeps_finite_params_and_leaves_its_neighbour_unchanged(
    same_sweep,
):
    # 1e20 overflows float32 within two minibatch steps (V ~ 1e21, its square ~ 1e43).
    mixed = sweep_jit(jax.random.key(0), stack([SMALL, dataclasses.replace(SMALL, learning_rate=1e20)]))
    assert bool(mixed[1]["diverged"][1, -1]), "the overflowing member must be flagged"
    assert not bool(mixed[1]["diverged"][0].any())
    assert bool(mixed[0].diverged[1]) and not bool(mixed[0].diverged[0])
    for leaf in jax.tree.leaves(member(mixed[0].params, 1)):
        assert np.isfinite(np.asarray(leaf)).all()
    assert_trees_bitwise_equal(member(mixed, 0), member(same_sweep, 0))


@pytest.mark.parametrize(
    "field, value",
    [
        ("env_id", "NoSuchEnv-v0"),
        ("num_envs", 0),
        ("num_steps", -1),
        ("update_epochs", 0),
        ("num_minibatches", 3),  # 4 * 128 = 512 is not divisible by 3
        ("total_timesteps", 100),  # fewer than one iteration
        ("gamma", 0.0),
        ("gamma", 1.5),
        ("gae_lambda", -0.1),
        ("gae_lambda", 1.1),
        ("clip_eps", 0.0),
        ("learning_rate", -1.0),
        ("objective", "trust_region"),
        ("actor_hidden", ()),
    ],
)
def test_config_rejects_invalid_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ppo.Config(**{field: value})


def test_config_derived_counts_match_the_defaults():
    config = ppo.Config()
    assert (config.steps_per_iteration, config.num_iterations, config.minibatch_size) == (512, 976, 128)
    assert config.gamma == 0.99 and config.gae_lambda == 0.95 and config.clip_eps == 0.2


@pytest.mark.bitwise_across_programs
def test_chunked_run_equals_one_run_bitwise(small_run):
    state = ppo.init(jax.random.key(0), SMALL)
    state, first = run_jit(state, SMALL, 2)
    state, second = run_jit(state, SMALL, 2)
    chunked = (state, jax.tree.map(lambda a, b: jnp.concatenate([a, b]), first, second))
    assert_trees_bitwise_equal(chunked, small_run)


@pytest.mark.bitwise_across_programs
def test_progress_callback_sees_every_iteration_and_changes_nothing(small_run):
    seen = []
    with_progress = train_jit(jax.random.key(0), SMALL, progress=seen.append)
    jax.effects_barrier()
    assert_trees_bitwise_equal(with_progress, small_run)
    assert sorted(int(m["env_steps"]) for m in seen) == list(32 * np.arange(1, 5))


def test_policy_loss_of_each_objective_matches_its_formula():
    """ppo_loss on a 2-sample minibatch with known ratios, against the formulas by hand."""
    config = dataclasses.replace(SMALL, normalize_advantages=False, ent_coef=0.0, vf_coef=0.0)
    parts = ppo.make_parts(config)
    params = parts.network.init(jax.random.key(0), jnp.zeros((4,)))
    obs = jnp.array([[0.01, 0.0, 0.02, 0.0], [0.0, -0.01, 0.0, 0.03]])
    logits, values = parts.network.apply(params, obs)
    action = jnp.array([0, 1])
    new_log_prob = Categorical(logits.shape[-1]).log_prob(logits, action)
    old_log_prob = new_log_prob - jnp.log(jnp.array([1.5, 0.5]))  # ratios 1.5 and 0.5
    old_logits = jnp.zeros_like(logits)
    advantages = jnp.array([2.0, -2.0])
    batch = ppo.Batch(obs, action, old_log_prob, values, old_logits, advantages, values + advantages)
    kl = float(numpy_kl(old_logits, logits).mean())
    expected = {
        "clip": -(1.2 * 2.0 + 0.8 * -2.0) / 2,  # both ratios clipped
        "none": -(1.5 * 2.0 + 0.5 * -2.0) / 2,
        "kl_penalty": -(1.5 * 2.0 + 0.5 * -2.0) / 2 + 0.5 * kl,  # beta = 0.5
    }
    for objective, value in expected.items():
        config_o = dataclasses.replace(config, objective=objective)
        loss, aux = ppo.ppo_loss(params, batch, jnp.float32(0.5), config_o, parts.network)
        np.testing.assert_allclose(aux["policy_loss"], value, rtol=1e-5)
        np.testing.assert_allclose(loss, value, rtol=1e-5)
        np.testing.assert_allclose(aux["clip_fraction"], 1.0)


def test_clip_fraction_counts_only_ratios_strictly_outside_the_clip_band():
    """A one-sample minibatch whose ratio r (about 1.5) is computed here as ppo_loss computes it:
    with clip_eps = |r - 1| exactly, r sits on the band's edge and is not counted; one float32
    step below that, it is."""
    parts = ppo.make_parts(SMALL)
    params = parts.network.init(jax.random.key(0), jnp.zeros((4,)))
    obs, action = jnp.array([[0.01, 0.0, 0.02, 0.0]]), jnp.array([0])
    logits, values = parts.network.apply(params, obs)
    new_log_prob = Categorical(logits.shape[-1]).log_prob(logits, action)
    old_log_prob = new_log_prob - jnp.log(jnp.array([1.5]))
    ratio = jnp.exp(new_log_prob - old_log_prob)
    edge = np.float32(np.abs(np.asarray(ratio)[0] - np.float32(1.0)))
    batch = ppo.Batch(obs, action, old_log_prob, values, logits, jnp.ones(1), values)
    for clip_eps, expected in [(edge, 0.0), (np.nextafter(edge, np.float32(0)), 1.0)]:
        config = dataclasses.replace(SMALL, clip_eps=float(clip_eps))
        _, aux = ppo.ppo_loss(params, batch, jnp.float32(0.5), config, parts.network)
        assert float(aux["clip_fraction"]) == expected, (clip_eps, float(ratio[0]))


def test_evaluate_is_vmappable_over_trained_states(seed_sweep):
    keys, (states, _) = seed_sweep
    returns = jax.jit(jax.vmap(lambda k, s: ppo.evaluate(k, SMALL, s, 4)))(keys, states)
    chex.assert_shape(returns, (2, 4))
    for i in range(2):
        np.testing.assert_array_equal(returns[i], ppo.evaluate(keys[i], SMALL, member(states, i), 4))
    assert_cartpole_episode_returns(returns)


def assert_cartpole_episode_returns(returns):
    """Returns of complete CartPole episodes of a barely trained policy: +1 per step, so whole
    numbers; at least 8 (a constant push drops the pole in 8 steps at the fastest, Gymnasium);
    under the 500-step limit."""
    returns = np.asarray(returns)
    np.testing.assert_array_equal(returns, np.round(returns))
    assert (returns >= 8).all() and (returns < 500).all(), returns


# ---------------------------------------------------------------------------------------------
# The KL penalty objective where the KL matters, the beta rule against the measured KL, and
# the two non-clip objectives learning a probe
# ---------------------------------------------------------------------------------------------


def numpy_kl(old_logits, new_logits) -> np.ndarray:
    """KL(p_old || p_new) per row, float64, from the two probability vectors."""
    def softmax(z):
        z = np.asarray(z, np.float64)
        e = np.exp(z - z.max(axis=-1, keepdims=True))
        return e / e.sum(axis=-1, keepdims=True)

    p_old, p_new = softmax(old_logits), softmax(new_logits)
    return np.sum(p_old * np.log(p_old / p_new), axis=-1)


def test_kl_penalty_adds_beta_times_the_exact_kl_where_it_is_a_large_part_of_the_loss():
    config = dataclasses.replace(SMALL, normalize_advantages=False, ent_coef=0.0, vf_coef=0.0)
    parts = ppo.make_parts(config)
    params = parts.network.init(jax.random.key(0), jnp.zeros((4,)))
    obs = jnp.array([[0.01, 0.0, 0.02, 0.0], [0.0, -0.01, 0.0, 0.03]])
    logits, values = parts.network.apply(params, obs)
    action = jnp.array([0, 1])
    new_log_prob = Categorical(logits.shape[-1]).log_prob(logits, action)
    old_log_prob = new_log_prob - jnp.log(jnp.array([1.5, 0.5]))  # ratios 1.5 and 0.5
    old_logits = jnp.array([[2.0, -1.0], [-1.5, 1.0]])  # far from the current policy
    advantages = jnp.array([2.0, -2.0])
    batch = ppo.Batch(obs, action, old_log_prob, values, old_logits, advantages, values + advantages)
    kl = numpy_kl(old_logits, logits).mean()
    assert 0.1 < kl < 2.0, kl
    beta = 2.0
    surrogate = (1.5 * 2.0 + 0.5 * -2.0) / 2
    expected = -surrogate + beta * kl
    assert beta * kl > 0.2 * abs(expected)  # the penalty is a sizeable part of the loss
    config_kl = dataclasses.replace(config, objective="kl_penalty")
    loss, aux = ppo.ppo_loss(params, batch, jnp.float32(beta), config_kl, parts.network)
    np.testing.assert_allclose(aux["policy_loss"], expected, rtol=1e-5)
    np.testing.assert_allclose(loss, expected, rtol=1e-5)
    # and the penalty scales with beta: beta = 0 is the plain surrogate
    loss0, _ = ppo.ppo_loss(params, batch, jnp.float32(0.0), config_kl, parts.network)
    np.testing.assert_allclose(loss0, -surrogate, rtol=1e-5)


# kl_target as a multiple of the KL measured after the first update: the rule halves beta
# below kl_target / 1.5, doubles it above kl_target * 1.5 and keeps it in between.
@pytest.mark.parametrize(
    "target_over_kl, expected_ratio",
    [
        (100.0, 0.5),  # KL far below the band
        (1.6, 0.5),  # KL = target / 1.6 < target / 1.5
        (1.4, 1.0),  # KL = target / 1.4: inside
        (1.0, 1.0),  # on target
        (1 / 1.4, 1.0),  # KL = 1.4 target: inside
        (1 / 1.6, 2.0),  # KL = 1.6 target > 1.5 target
        (0.01, 2.0),  # KL far above the band
    ],
)
def test_kl_penalty_beta_follows_the_rule_on_the_kl_measured_after_the_update(
    target_over_kl, expected_ratio, first_kl_iteration
):
    measured_kl, config = first_kl_iteration
    config = dataclasses.replace(config, kl_target=float(target_over_kl * measured_kl))
    state = ppo.init(jax.random.key(0), config)
    new_state, metrics = run_jit(state, config, 1)
    np.testing.assert_allclose(float(new_state.kl_beta), expected_ratio * config.kl_beta_init)
    np.testing.assert_allclose(float(metrics["kl_beta"][0]), expected_ratio * config.kl_beta_init)


@pytest.fixture(scope="module")
def first_kl_iteration():
    """(KL(pi_old || pi_new) over the first iteration's batch, measured in numpy, the config).

    kl_target only enters the beta rule after the update, so the first iteration's update and
    its KL are the same whatever kl_target is.
    """
    config = dataclasses.replace(
        SMALL, objective="kl_penalty", kl_beta_init=0.8, learning_rate=1e-2
    )
    parts = ppo.make_parts(config)
    state = ppo.init(jax.random.key(0), config)
    new_state, _ = run_jit(state, config, 1)
    _, rollout_key, _ = jax.random.split(state.rng, 3)  # the split `ppo.iterate` makes
    _, transitions, _, _, _ = ppo.collect(rollout_key, state.params, state.runner, config, parts)
    obs = transitions.obs.reshape(-1, transitions.obs.shape[-1])
    old_logits = parts.network.apply(state.params, obs, method=ppo.ActorCritic.logits)
    new_logits = parts.network.apply(new_state.params, obs, method=ppo.ActorCritic.logits)
    kl = float(numpy_kl(old_logits, new_logits).mean())
    assert kl > 1e-4, kl  # the update moved the policy, so the rule has a KL to act on
    return kl, config


@pytest.mark.timeout(120)
@pytest.mark.parametrize("objective", ["kl_penalty", "none"])
def test_non_clip_objectives_learn_the_rewarded_action(objective):
    config = probe_config("Probe-ActionReward-v0", objective=objective)
    state, metrics = train_jit(jax.random.key(0), config)
    assert policy_of(config, state, [[0.0]])[0, 1] > 0.9
    assert not metrics["diverged"].any()
