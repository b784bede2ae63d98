"""DQN: TD targets, schedules and update timing, probe environments, seeding, sweeps, contract."""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import dqn_probe_envs  # noqa: F401  (registers the probe environments)
import rljax
from rljax.core import replay
from rljax.algos import dqn
from rljax.core import policies
from rljax.core.config import stack
from rljax.core.rollout import init_runner, step_envs
from tests.tiny import assert_trees_differ, raw

# 100 iterations of 2 vectorised steps of 2 envs; learning from 40 env steps, target every 16.
TINY = dqn.Config(
    env_id="CartPole-v1",
    total_timesteps=400,
    num_envs=2,
    train_frequency=4,
    buffer_size=64,
    batch_size=8,
    learning_starts=40,
    target_update_interval=16,
    hidden_sizes=(8,),
    epsilon_decay_steps=200,
)

# Traced at most once for every call in this file: new keys and new leaf values reuse it.
TRAIN = jax.jit(chex.assert_max_traces(dqn.train, n=1))


def assert_trees_bitwise_equal(a, b):
    """chex's leaf-naming equality, typed keys compared through their data."""
    chex.assert_trees_all_equal(raw(a), raw(b))


def _data(state: dqn.TrainState):
    """The state without its typed key (compared through its key data)."""
    return state.replace(rng=jax.random.key_data(state.rng))


# --- TD targets ---------------------------------------------------------------------------


def test_td_target_does_not_bootstrap_at_termination():
    target = dqn.td_target(
        reward=jnp.array([1.0, 1.0]),
        terminated=jnp.array([True, False]),
        next_q_target=jnp.array([[3.0, 5.0], [2.0, 4.0]]),
        gamma=0.9,
    )
    np.testing.assert_allclose(np.asarray(target), [1.0, 1.0 + 0.9 * 4.0], rtol=1e-6)


def test_double_dqn_target_evaluates_the_online_argmax_with_the_target_network():
    target = dqn.td_target(
        reward=jnp.array([0.5, 0.5]),
        terminated=jnp.array([False, False]),
        next_q_target=jnp.array([[3.0, 5.0], [2.0, 4.0]]),
        gamma=0.5,
        next_q_online=jnp.array([[9.0, 0.0], [0.0, 1.0]]),
    )
    np.testing.assert_allclose(np.asarray(target), [0.5 + 0.5 * 3.0, 0.5 + 0.5 * 4.0], rtol=1e-6)


def test_double_dqn_target_takes_each_rows_own_online_argmax():
    # three rows, two actions: the online argmax is 0, 1, 1 row by row -> target values 3, 4, 6
    target = dqn.td_target(
        reward=jnp.array([0.5, 0.5, 0.5]),
        terminated=jnp.array([False, False, False]),
        next_q_target=jnp.array([[3.0, 5.0], [2.0, 4.0], [7.0, 6.0]]),
        gamma=0.5,
        next_q_online=jnp.array([[9.0, 0.0], [0.0, 1.0], [2.0, 3.0]]),
    )
    np.testing.assert_allclose(np.asarray(target), [2.0, 2.5, 3.5], rtol=1e-6)


def test_td_target_keeps_the_q_values_dtype():
    # float16 Q-values and rewards: 1 + 0.5 * 3 = 2.5 and 1 (terminated), exact in float16
    target = dqn.td_target(
        reward=jnp.array([1.0, 1.0], jnp.float16),
        terminated=jnp.array([False, True]),
        next_q_target=jnp.array([[3.0, 2.0], [8.0, 9.0]], jnp.float16),
        gamma=0.5,
    )
    assert target.dtype == jnp.float16
    np.testing.assert_array_equal(np.asarray(target, np.float32), [2.5, 1.0])


def test_truncation_bootstraps_from_final_observation():
    env, env_params = rljax.make("CartPole-v1")
    runner = init_runner(jax.random.key(0), env, env_params, 1)
    runner = runner._replace(env_state=runner.env_state.replace(time=jnp.array([499], jnp.int32)))
    new_runner, transition, _ = step_envs(
        jax.random.key(1), runner, jnp.array([0], jnp.int32), env, env_params
    )
    assert bool(transition.truncated[0]) and not bool(transition.terminated[0])
    experience = replay.experience_from_transition(transition)
    # The stored next observation is the one the step reached, not the auto-reset's.
    assert not np.allclose(np.asarray(experience.next_obs), np.asarray(new_runner.obs))
    obs = np.asarray(runner.obs[0])  # Euler: x' = x + tau * x_dot, theta' = theta + tau * theta_dot
    np.testing.assert_allclose(
        np.asarray(experience.next_obs[0, [0, 2]]),
        obs[[0, 2]] + env_params.tau * obs[[1, 3]],
        rtol=1e-5,
    )
    network = dqn.make_network(TINY, env.num_actions)
    params = network.init(jax.random.key(2), jnp.zeros((4,)))
    next_q = network.apply(params, experience.next_obs)
    target = dqn.td_target(experience.reward, experience.terminated, next_q, 0.99)
    expected = 1.0 + 0.99 * np.max(np.asarray(next_q[0]))
    np.testing.assert_allclose(np.asarray(target), [expected], rtol=1e-6)


def _tiny_networks():
    """TINY's Q-network for CartPole (4 obs, 2 actions) with online and target parameters."""
    network = dqn.make_network(TINY, 2)
    return (network, network.init(jax.random.key(0), jnp.zeros((4,))),
            network.init(jax.random.key(1), jnp.zeros((4,))))


def test_td_loss_is_the_mean_squared_error_against_the_target_network():
    network, params, target_params = _tiny_networks()
    batch = replay.Experience(
        obs=jax.random.normal(jax.random.key(2), (5, 4)),
        action=jnp.array([0, 1, 1, 0, 1], jnp.int32),
        reward=jnp.arange(5.0),
        terminated=jnp.array([True, False, False, True, False]),
        next_obs=jax.random.normal(jax.random.key(3), (5, 4)),
    )
    loss, q_mean = dqn.td_loss(params, target_params, batch, network, TINY)
    q = np.asarray(network.apply(params, batch.obs))[np.arange(5), np.asarray(batch.action)]
    next_q = np.asarray(network.apply(target_params, batch.next_obs)).max(axis=-1)
    y = np.asarray(batch.reward) + 0.99 * (1 - np.asarray(batch.terminated)) * next_q
    np.testing.assert_allclose(float(loss), np.mean((q - y) ** 2), rtol=1e-5)
    np.testing.assert_allclose(float(q_mean), q.mean(), rtol=1e-5)
    huber = dataclasses.replace(TINY, loss="huber")
    huber_loss, _ = dqn.td_loss(params, target_params, batch, network, huber)
    error = np.abs(q - y)
    expected = np.where(error <= 1, 0.5 * error**2, error - 0.5).mean()
    np.testing.assert_allclose(float(huber_loss), expected, rtol=1e-5)


# --- schedules and timing -----------------------------------------------------------------


def test_epsilon_decays_linearly_over_the_first_250k_steps_then_stays():
    config = dqn.Config()
    values = [float(dqn.epsilon_at(config, t)) for t in (0, 125_000, 250_000, 400_000)]
    np.testing.assert_allclose(values, [1.0, 0.525, 0.05, 0.05], rtol=1e-6)


def test_default_config_counts_match_cleanrl_and_purejaxrl():
    config = dqn.Config()
    assert config.num_iterations == 50_000
    assert config.steps_per_iteration == 10 and config.vector_steps_per_iteration == 1
    # gradient steps at env steps 10_010, 10_020, ..., 500_000; target updates at 10_500, ...
    assert (config.total_timesteps - config.learning_starts) // config.train_frequency == 49_000
    assert (
        config.total_timesteps // config.target_update_interval
        - config.learning_starts // config.target_update_interval
    ) == 980
    # CleanRL's dqn_jax.py / PureJaxRL's dqn.py: lr 2.5e-4, batch 128; rljax's default takes a
    # smaller step on a larger batch, and REFERENCE_DEFAULTS gives theirs back
    assert (config.learning_rate, config.batch_size) == (1e-4, 256)
    reference = dqn.Config(**dqn.REFERENCE_DEFAULTS)
    assert (reference.learning_rate, reference.batch_size) == (2.5e-4, 128)
    assert set(dqn.REFERENCE_DEFAULTS) == {"learning_rate", "batch_size"}


@pytest.mark.timeout(240)
@pytest.mark.bitwise_across_programs
def test_gradient_steps_and_target_updates_happen_exactly_on_schedule():
    one_iteration = jax.jit(dqn.run, static_argnums=2)
    state = dqn.init(jax.random.key(0), TINY)
    chunks = []
    for _ in range(TINY.num_iterations):
        before = state
        state, metrics = one_iteration(state, TINY, 1)
        chunks.append(metrics)
        env_steps = int(metrics["env_steps"][0])
        learned = env_steps > TINY.learning_starts
        assert int(state.gradient_steps - before.gradient_steps) == int(learned)
        (assert_trees_differ if learned else assert_trees_bitwise_equal)(state.params, before.params)
        if learned and env_steps % TINY.target_update_interval == 0:
            assert_trees_bitwise_equal(state.target_params, state.params)  # tau = 1 copies
        else:
            assert_trees_bitwise_equal(state.target_params, before.target_params)
        np.testing.assert_allclose(
            float(metrics["epsilon"][0]),
            float(dqn.epsilon_at(TINY, env_steps - TINY.steps_per_iteration)),
            rtol=1e-6,
        )
    assert int(state.gradient_steps) == (TINY.total_timesteps - TINY.learning_starts) // 4
    # ... and running in 100 chunks gives bitwise what one call gives.
    whole_state, whole_metrics = TRAIN(jax.random.key(0), TINY)
    chunked = jax.tree.map(lambda *xs: jnp.concatenate(xs), *chunks)
    assert_trees_bitwise_equal(_data(state), _data(whole_state))
    assert_trees_bitwise_equal(chunked, whole_metrics)


def test_metrics_have_one_entry_per_iteration_and_count_env_steps():
    _, metrics = TRAIN(jax.random.key(0), TINY)
    for name in ("env_steps", "episode_return", "episode_length", "q_loss", "q_mean", "epsilon",
                 "diverged"):
        chex.assert_shape(metrics[name], (TINY.num_iterations,))
    np.testing.assert_array_equal(np.asarray(metrics["env_steps"]), 4 * np.arange(1, 101))
    # CartPole pays +1 per step: each iteration's mean return of the episodes that ended in it
    # is their mean length, and episodes end (at least 8 steps long) once the first has
    returns, lengths = np.asarray(metrics["episode_return"]), np.asarray(metrics["episode_length"])
    np.testing.assert_allclose(returns, lengths, rtol=1e-6)
    ended = lengths > 0
    assert ended[-1] and (lengths[ended] >= 8).all() and len(np.unique(lengths[ended])) > 1
    assert np.all(np.asarray(metrics["q_loss"][:9]) == 0)  # no learning through 36 env steps
    assert np.all(np.asarray(metrics["q_loss"][10:]) > 0)


# --- probe environments -------------------------------------------------------------------


def _probe_q(kind: str) -> np.ndarray:
    config = dqn.Config(
        env_id=f"dqn-probe-{kind}", total_timesteps=4000, num_envs=4, train_frequency=4,
        buffer_size=512, batch_size=32, learning_starts=200, target_update_interval=40,
        hidden_sizes=(16,), learning_rate=3e-3, gamma=0.5, epsilon_decay_steps=1000,
    )
    state, metrics = jax.jit(dqn.train)(jax.random.key(0), config)
    assert not bool(metrics["diverged"][-1])
    network = dqn.make_network(config, 2)
    return np.asarray(network.apply(state.params, jnp.array([[0.0], [1.0]])))


@pytest.mark.timeout(120)
def test_one_step_probe_q_converges_to_the_reward():
    np.testing.assert_allclose(_probe_q("one-step")[1], [1.0, 1.0], atol=0.02)


@pytest.mark.timeout(120)
def test_two_step_probe_q_converges_to_discounted_reward():
    q = _probe_q("two-step")
    np.testing.assert_allclose(q[0], [0.5, 0.5], atol=0.02)  # gamma * 1
    np.testing.assert_allclose(q[1], [1.0, 1.0], atol=0.02)


@pytest.mark.timeout(120)
def test_truncated_probe_bootstraps_through_every_time_limit():
    np.testing.assert_allclose(_probe_q("truncated")[1], [2.0, 2.0], atol=0.05)  # 1 / (1 - gamma)


# --- determinism, seeding, sweeps ---------------------------------------------------------


def test_same_key_same_config_is_bitwise_the_same_run():
    a = TRAIN(jax.random.key(3), TINY)
    b = TRAIN(jax.random.key(3), TINY)
    assert_trees_bitwise_equal((_data(a[0]), a[1]), (_data(b[0]), b[1]))


def test_new_leaf_values_reuse_the_compiled_program():
    faster = dataclasses.replace(TINY, learning_rate=1e-3, gamma=0.9, epsilon_end=0.1)
    TRAIN(jax.random.key(4), faster)  # assert_max_traces raises on a second trace


@pytest.mark.timeout(180)
def test_vmapped_seeds_differ_and_a_member_ignores_its_neighbours():
    # purejaxrl#35: a PRNGKey(0) inside train made every vmapped seed the same run.
    sweep = jax.jit(jax.vmap(dqn.train, in_axes=(0, None)))
    k0, k1, k2 = jax.random.split(jax.random.key(7), 3)
    state_a, metrics_a = sweep(jnp.stack([k0, k1]), TINY)
    state_b, metrics_b = sweep(jnp.stack([k0, k2]), TINY)
    first = lambda tree: jax.tree.map(lambda x: x[0], tree)  # noqa: E731
    second = lambda tree: jax.tree.map(lambda x: x[1], tree)  # noqa: E731
    assert_trees_bitwise_equal(first((_data(state_a), metrics_a)), first((_data(state_b), metrics_b)))
    assert_trees_differ(first(state_a.params), second(state_a.params))
    assert not np.array_equal(
        np.asarray(metrics_a["episode_return"][0]), np.asarray(metrics_a["episode_return"][1])
    )
    # evaluate is vmappable over the stacked states.
    returns = jax.jit(jax.vmap(lambda k, s: dqn.evaluate(k, TINY, s, 3)))(
        jax.random.split(jax.random.key(8), 2), state_a
    )
    chex.assert_shape(returns, (2, 3))
    keys = jax.random.split(jax.random.key(8), 2)
    evaluate_one = jax.jit(lambda k, s: dqn.evaluate(k, TINY, s, 3))  # one program for both members
    for i in range(2):
        member = jax.tree.map(lambda x: x[i], state_a)
        np.testing.assert_array_equal(returns[i], evaluate_one(keys[i], member))
    _assert_cartpole_episode_returns(returns)


def _assert_cartpole_episode_returns(returns):
    """Returns of complete CartPole episodes of a barely trained policy: +1 per step, so whole
    numbers; at least 8 (a constant push drops the pole in 8 steps at the fastest, Gymnasium);
    under the 500-step limit."""
    returns = np.asarray(returns)
    np.testing.assert_array_equal(returns, np.round(returns))
    assert (returns >= 8).all() and (returns < 500).all(), returns


@pytest.mark.timeout(180)
def test_divergence_in_a_learning_rate_sweep_leaves_the_other_member_untouched():
    sweep = jax.jit(jax.vmap(dqn.train, in_axes=(None, 0)))

    def with_lr(lr):
        return dataclasses.replace(TINY, learning_rate=lr)

    key = jax.random.key(11)
    state_bad, metrics_bad = sweep(key, stack([with_lr(2.5e-4), with_lr(1e30)]))
    state_ok, metrics_ok = sweep(key, stack([with_lr(2.5e-4), with_lr(1e-3)]))
    assert bool(metrics_bad["diverged"][1, -1]) and not bool(metrics_bad["diverged"][0, -1])
    assert not bool(metrics_ok["diverged"][1, -1])
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(state_bad.params))
    first = lambda tree: jax.tree.map(lambda x: x[0], tree)  # noqa: E731
    assert_trees_bitwise_equal(
        first((_data(state_bad), metrics_bad)), first((_data(state_ok), metrics_ok))
    )


@pytest.mark.bitwise_across_programs
def test_progress_callback_sees_every_iteration_without_changing_results():
    seen = []
    run = jax.jit(lambda key: dqn.train(key, TINY, progress=lambda m: seen.append(m)))
    state, metrics = run(jax.random.key(0))
    jax.effects_barrier()
    assert len(seen) == TINY.num_iterations
    assert sorted(int(m["env_steps"]) for m in seen) == list(range(4, 401, 4))
    reference = TRAIN(jax.random.key(0), TINY)
    assert_trees_bitwise_equal((_data(state), metrics), (_data(reference[0]), reference[1]))


def test_greedy_evaluation_returns_complete_episode_returns():
    state, _ = TRAIN(jax.random.key(0), TINY)
    returns = jax.jit(lambda k: dqn.evaluate(k, TINY, state, num_episodes=4))(jax.random.key(1))
    chex.assert_shape(returns, (4,))
    _assert_cartpole_episode_returns(returns)


# --- validation ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "field, value",
    [
        ("env_id", "NoSuchEnv-v0"),
        ("num_envs", 0),
        ("batch_size", 20_000),  # > buffer_size
        ("learning_starts", 600_000),  # > total_timesteps
        ("learning_starts", -1),
        ("train_frequency", 15),  # not a multiple of num_envs
        ("target_update_interval", 505),  # not a multiple of train_frequency
        ("hidden_sizes", ()),
        ("loss", "l1"),
        ("double_dqn", 1),
        ("learning_rate", 0.0),
        ("gamma", 1.5),
        ("tau", 0.0),
        ("epsilon_start", 1.2),
        ("epsilon_end", -0.1),
        ("epsilon_decay_steps", 0),
    ],
)
def test_invalid_config_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        dqn.Config(**{field: value})


def test_config_round_trips_through_a_dict():
    config = dqn.Config(double_dqn=True, loss="huber", learning_rate=1e-3)
    assert rljax.core.config.from_dict(dqn.Config, rljax.core.config.to_dict(config)) == config


@pytest.mark.timeout(120)
def test_train_runs_without_jit():
    state, metrics = dqn.train(jax.random.key(0), TINY)
    chex.assert_shape(metrics["q_loss"], (TINY.num_iterations,))
    jitted_state, jitted_metrics = TRAIN(jax.random.key(0), TINY)
    np.testing.assert_array_equal(
        np.asarray(metrics["env_steps"]), np.asarray(jitted_metrics["env_steps"])
    )
    # Eager init and the compiled one may round differently; the runs must still agree closely
    # at the start (later they may drift apart, as chaotic training amplifies last-bit changes).
    np.testing.assert_allclose(
        np.asarray(metrics["episode_return"][:5]), np.asarray(jitted_metrics["episode_return"][:5])
    )


# --- Double DQN and Polyak averaging, through training --------------------------------------


def _constant_q_params(config: dqn.Config, q_values) -> dict:
    """Q-network parameters whose output is `q_values` for every observation: every kernel and
    hidden bias zero, the output bias = q_values (so every gradient but the output bias's is 0)."""
    network = dqn.make_network(config, 2)
    params = network.init(jax.random.key(0), jnp.zeros((1,)))
    params = jax.tree.map(jnp.zeros_like, params)
    output = params["params"]["MLP_0"]["Dense_1"]
    params["params"]["MLP_0"]["Dense_1"] = {**output, "bias": jnp.asarray(q_values, jnp.float32)}
    return params


@pytest.mark.parametrize("double_dqn", [False, True])
def test_double_dqn_changes_the_first_gradient_step_as_computed_by_hand(double_dqn):
    """The truncated probe: s = s' = [1], reward 1, never terminated. Online Q = (2, 1) and
    target Q = (0, 3) everywhere; epsilon 0, so every stored action is argmax online = 0.

    vanilla: y = 1 + 0.5 * max(0, 3) = 2.5,  loss (2 - 2.5)^2 = 0.25, dL/dQ(s, 0) = -1
    double:  y = 1 + 0.5 * Q_target(s', argmax online = 0) = 1,  loss (2 - 1)^2 = 1, dL/dQ = +2
    Adam's first step moves Q(., 0) by -lr * sign(dL/dQ): to 2 + lr (vanilla), 2 - lr (double).
    """
    lr = 0.01
    config = dqn.Config(
        env_id="dqn-probe-truncated", total_timesteps=4, num_envs=1, train_frequency=1,
        buffer_size=8, batch_size=4, learning_starts=3, target_update_interval=1000,
        hidden_sizes=(4,), learning_rate=lr, gamma=0.5, epsilon_start=0.0, epsilon_end=0.0,
        double_dqn=double_dqn,
    )
    state = dqn.init(jax.random.key(0), config)
    state = state.replace(
        params=_constant_q_params(config, [2.0, 1.0]),
        target_params=_constant_q_params(config, [0.0, 3.0]),
    )
    state, metrics = jax.jit(dqn.run, static_argnums=2)(state, config, 4)
    np.testing.assert_array_equal(np.asarray(state.buffer.storage.action[:4]), 0)
    np.testing.assert_array_equal(np.asarray(metrics["q_loss"][:3]), 0.0)  # before learning
    np.testing.assert_allclose(float(metrics["q_loss"][3]), 1.0 if double_dqn else 0.25, rtol=1e-6)
    np.testing.assert_allclose(float(metrics["q_mean"][3]), 2.0, rtol=1e-6)
    q = dqn.make_network(config, 2).apply(state.params, jnp.ones((1,)))
    np.testing.assert_allclose(np.asarray(q), [2.0 - lr if double_dqn else 2.0 + lr, 1.0], rtol=1e-6)


def test_polyak_target_is_the_running_average_of_the_online_params_by_hand():
    """tau = 0.3, a target update every 2 env steps once learning has started (after 2 steps):
    target_k = 0.3 * online_k + 0.7 * target_{k-1} at env steps 4, 6, ..., 12, computed in
    numpy from the online parameters the run produced after each iteration."""
    tau = 0.3
    config = dqn.Config(
        env_id="CartPole-v1", total_timesteps=12, num_envs=1, train_frequency=1,
        buffer_size=16, batch_size=4, learning_starts=2, target_update_interval=2,
        hidden_sizes=(8,), learning_rate=1e-2, tau=tau,
    )
    one_iteration = jax.jit(dqn.run, static_argnums=2)
    state = dqn.init(jax.random.key(0), config)
    expected = jax.tree.map(lambda x: np.asarray(x, np.float64), state.params)
    updates = 0
    for env_steps in range(1, config.num_iterations + 1):
        state, _ = one_iteration(state, config, 1)
        online = jax.tree.map(np.asarray, state.params)
        if env_steps > 2 and env_steps % 2 == 0:
            expected = jax.tree.map(lambda o, t: tau * o + (1 - tau) * t, online, expected)
            updates += 1
        chex.assert_trees_all_close(
            jax.tree.map(np.asarray, state.target_params), expected, rtol=1e-5, atol=1e-7
        )
    assert updates == 5
    # the average lags the online network (it is not a copy)
    assert_trees_differ(state.target_params, state.params)


# --- several gradient steps per iteration, gradient-norm clipping -------------------------


def _adam_on_output_bias(q0: float, target: float, lr: float, steps: int,
                         max_grad_norm: float = 0.0,
                         anneal_over: int = 0) -> tuple[float, list[float]]:
    """Adam (b1 0.9, b2 0.999, eps 1e-8; Kingma and Ba's bias correction) on one scalar
    Q(s, 0) with loss (Q - target)^2, its gradient first clipped to `max_grad_norm` (0: never),
    in float64; with `anneal_over` = K > 0 update t (1-based) uses lr x (1 - (t - 1) / K).
    Returns (Q after `steps` updates, the loss at each update)."""
    q, m, v, losses = q0, 0.0, 0.0, []
    for t in range(1, steps + 1):
        step_lr = lr * (1 - (t - 1) / anneal_over) if anneal_over else lr
        losses.append((q - target) ** 2)
        grad = 2.0 * (q - target)
        if max_grad_norm > 0 and abs(grad) > max_grad_norm:
            grad *= max_grad_norm / abs(grad)
        m = 0.9 * m + 0.1 * grad
        v = 0.999 * v + 0.001 * grad**2
        q -= step_lr * (m / (1 - 0.9**t)) / (np.sqrt(v / (1 - 0.999**t)) + 1e-8)
    return q, losses


def _probe_config(**fields) -> dqn.Config:
    """The truncated probe with learning only in the 4th (last) iteration; no target update."""
    return dqn.Config(
        env_id="dqn-probe-truncated", total_timesteps=4, num_envs=1, train_frequency=1,
        buffer_size=8, batch_size=4, learning_starts=3, target_update_interval=1000,
        hidden_sizes=(4,), gamma=0.5, epsilon_start=0.0, epsilon_end=0.0, **fields,
    )


# 2: the fewest steps that take the scan over steps (1 has a program of its own)
@pytest.mark.parametrize("gradient_steps", [1, 2])
def test_gradient_steps_are_that_many_adam_updates_against_one_fixed_target(gradient_steps):
    """Online Q = (2, 1), target Q = (0, 3): y = 1 + 0.5 * 3 = 2.5 at every step, since the
    target network stays fixed through the iteration's steps. Only Q(., 0)'s output bias has a
    gradient, so the run must equal `gradient_steps` scalar Adam updates computed by hand."""
    lr = 0.2
    config = _probe_config(learning_rate=lr, gradient_steps=gradient_steps)
    state = dqn.init(jax.random.key(0), config)
    state = state.replace(params=_constant_q_params(config, [2.0, 1.0]),
                          target_params=_constant_q_params(config, [0.0, 3.0]))
    state, metrics = jax.jit(dqn.run, static_argnums=2)(state, config, 4)
    expected_q, losses = _adam_on_output_bias(2.0, 2.5, lr, gradient_steps)
    q = dqn.make_network(config, 2).apply(state.params, jnp.ones((1,)))
    np.testing.assert_allclose(np.asarray(q), [expected_q, 1.0], rtol=1e-5)
    np.testing.assert_allclose(float(metrics["q_loss"][3]), np.mean(losses), rtol=1e-5)
    np.testing.assert_array_equal(np.asarray(metrics["q_loss"][:3]), 0.0)
    assert int(state.gradient_steps) == gradient_steps
    assert int(optax.tree_utils.tree_get(state.opt_state, "count")) == gradient_steps
    chex.assert_trees_all_equal(state.target_params, _constant_q_params(config, [0.0, 3.0]))


def test_gradient_steps_are_counted_over_a_whole_run():
    """TINY learns in the iterations after env step 40 (every 4 env steps): 90 iterations."""
    config = dataclasses.replace(TINY, gradient_steps=5)
    state, _ = jax.jit(dqn.train)(jax.random.key(0), config)
    assert int(state.gradient_steps) == 5 * (400 - 40) // 4
    assert config.num_gradient_steps == 5 * (400 - 40) // 4


def _q_after_probe_run(config: dqn.Config) -> float:
    """Q(s, 0) after the probe's 4 iterations from online Q = (2, 1), target Q = (0, 3)."""
    state = dqn.init(jax.random.key(0), config)
    state = state.replace(params=_constant_q_params(config, [2.0, 1.0]),
                          target_params=_constant_q_params(config, [0.0, 3.0]))
    state, _ = jax.jit(dqn.run, static_argnums=2)(state, config, 4)
    return float(dqn.make_network(config, 2).apply(state.params, jnp.ones((1,)))[0])


def test_anneal_lr_decays_adam_step_linearly_to_zero_over_the_runs_gradient_steps():
    """The probe's run has 3 gradient steps (all in its last iteration), so with anneal_lr they
    use lr x 1, 2/3, 1/3: three scalar Adam updates by hand, different from constant lr."""
    lr = 0.2
    config = _probe_config(learning_rate=lr, gradient_steps=3, anneal_lr=True)
    assert config.num_gradient_steps == 3
    expected, _ = _adam_on_output_bias(2.0, 2.5, lr, 3, anneal_over=3)
    constant, _ = _adam_on_output_bias(2.0, 2.5, lr, 3)
    assert abs(expected - constant) > 1e-2  # the probe tells them apart
    np.testing.assert_allclose(_q_after_probe_run(config), expected, rtol=1e-5)


def test_max_grad_norm_clips_each_gradient_before_adam():
    """Gradients -1.0 then -0.6 (lr 0.2 moves Q from 2 to 2.2): clipped to norm 0.5 both are
    -0.5, so the second Adam step is a full lr; unclipped it is 0.957 lr (by hand)."""
    expected_clipped, _ = _adam_on_output_bias(2.0, 2.5, 0.2, 2, max_grad_norm=0.5)
    expected_plain, _ = _adam_on_output_bias(2.0, 2.5, 0.2, 2)
    assert abs(expected_clipped - expected_plain) > 5e-3  # the probe tells them apart
    for max_grad_norm, expected in ((0.5, expected_clipped), (0.0, expected_plain)):
        config = _probe_config(learning_rate=0.2, gradient_steps=2, max_grad_norm=max_grad_norm)
        np.testing.assert_allclose(_q_after_probe_run(config), expected, rtol=1e-5)


@pytest.mark.parametrize("field, value", [("gradient_steps", 0), ("gradient_steps", 1.5),
                                          ("max_grad_norm", -1.0), ("max_grad_norm", "10"),
                                          ("anneal_lr", 1)])
def test_new_dqn_fields_refuse_bad_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        dqn.Config(**{field: value})


# ---------------------------------------------------------------------------------------------
# Random numbers drawn ahead, a block of iterations at a time
# ---------------------------------------------------------------------------------------------


def test_epsilon_greedy_from_noise_explores_where_the_uniform_is_below_epsilon():
    q_values = jnp.array([[0.0, 1.0], [2.0, 0.0], [0.0, 3.0]])
    explore = jnp.array([0.05, 0.5, 0.29])
    random_action = jnp.array([0, 1, 0], jnp.int32)
    actions = policies.epsilon_greedy_from_noise(q_values, 0.3, explore, random_action)
    # rows 0 and 2 explore (0.05, 0.29 < 0.3) and take the random action; row 1 is greedy
    np.testing.assert_array_equal(actions, [0, 0, 0])
    np.testing.assert_array_equal(policies.epsilon_greedy_from_noise(q_values, 0.0, explore, random_action), [1, 0, 1])


@pytest.mark.parametrize("epsilon", [0.0, 0.4, 1.0])
def test_epsilon_greedy_takes_the_argmax_with_probability_one_minus_epsilon_plus_epsilon_over_a(epsilon):
    """P(argmax) = 1 - eps + eps/A and P(each other action) = eps/A: the definition, counted over
    40,000 draws (4 standard errors of slack)."""
    num, actions = 40_000, 4
    q_values = jnp.tile(jnp.array([0.0, 3.0, 1.0, 2.0]), (num, 1))  # argmax 1
    chosen = np.asarray(policies.epsilon_greedy(jax.random.key(5), q_values, epsilon))
    frequencies = np.bincount(chosen, minlength=actions) / num
    expected = np.full(actions, epsilon / actions)
    expected[1] += 1.0 - epsilon
    slack = 4 * np.sqrt(expected * (1 - expected) / num) + 1e-12
    assert np.all(np.abs(frequencies - expected) <= slack), (frequencies, expected)


def test_drawn_noise_is_what_epsilon_greedy_draws_from_the_same_key():
    q_values = jax.random.normal(jax.random.key(0), (500, 3))
    key = jax.random.key(1)
    explore, random_action = policies.exploration_noise(key, (500,), 3)
    np.testing.assert_array_equal(
        policies.epsilon_greedy(key, q_values, 0.4),
        policies.epsilon_greedy_from_noise(q_values, 0.4, explore, random_action))
    assert 0.3 < float(jnp.mean(explore < 0.4)) < 0.5 and set(np.unique(random_action)) == {0, 1, 2}


@pytest.mark.parametrize("block_size", [1])
@pytest.mark.bitwise_across_programs
def test_a_run_does_not_depend_on_how_many_iterations_draw_at_once(monkeypatch, block_size):
    """Block 1 draws every iteration's numbers in that iteration, as a loop would; any block
    size gives the same run bit for bit (the default block is DRAW_BLOCK)."""
    from rljax.core import training

    whole = jax.jit(dqn.train)(jax.random.key(4), TINY)
    monkeypatch.setattr(training, "DRAW_BLOCK", block_size)
    other = jax.jit(dqn.train)(jax.random.key(4), TINY)
    assert_trees_bitwise_equal(other[1], whole[1])
    assert_trees_bitwise_equal(jax.random.key_data(other[0].rng), jax.random.key_data(whole[0].rng))


# --- n-step returns -----------------------------------------------------------------------


def test_n_step_td_loss_bootstraps_with_the_windows_discount():
    network, params, target_params = _tiny_networks()
    batch = replay.NStepExperience(
        obs=jax.random.normal(jax.random.key(2), (3, 4)),
        action=jnp.array([0, 1, 1], jnp.int32),
        reward=jnp.array([1.0, 2.5, -1.0]),
        discount=jnp.array([0.0, 0.25, 0.125]),
        next_obs=jax.random.normal(jax.random.key(3), (3, 4)),
    )
    loss, _ = dqn.td_loss(params, target_params, batch, network, TINY)
    q = np.asarray(network.apply(params, batch.obs))[np.arange(3), np.asarray(batch.action)]
    next_q = np.asarray(network.apply(target_params, batch.next_obs)).max(axis=-1)
    y = np.asarray(batch.reward) + np.asarray(batch.discount) * next_q  # no second gamma
    np.testing.assert_allclose(float(loss), np.mean((q - y) ** 2), rtol=1e-5)


@pytest.mark.parametrize("n_step", [1, 2])
def test_n_step_training_targets_on_the_two_step_probe_by_hand(n_step):
    """The two-step probe, 1 env, epsilon 0, online Q = (2, 1), target Q = (0, 3) everywhere;
    4 env steps stored: [0] -> r 0, [1] -> r 1 terminated, twice. The one gradient step's
    targets, gamma 0.5: one-step y = 0 + 0.5 * 3 = 1.5 at the [0] steps; two-step y = 0 + 0.5 * 1
    = 0.5 there (the window ends terminated: no bootstrap); both y = 1 at the [1] steps. The
    loss is the mean of (2 - y)^2 over the slots the batch drew."""
    config = dqn.Config(
        env_id="dqn-probe-two-step", total_timesteps=4, num_envs=1, train_frequency=1,
        buffer_size=16, batch_size=16, learning_starts=3, target_update_interval=1000,
        hidden_sizes=(4,), learning_rate=0.01, gamma=0.5, epsilon_start=0.0, epsilon_end=0.0,
        n_step=n_step,
    )
    state = dqn.init(jax.random.key(0), config)
    state = state.replace(params=_constant_q_params(config, [2.0, 1.0]),
                          target_params=_constant_q_params(config, [0.0, 3.0]))
    env, env_params = rljax.make(config.env_id)
    # the 4th iteration's batch: its random words, drawn ahead as the run draws them
    bits = dqn.draw_noise(state, 4, config, dqn.make_parts(config)).sample_bits[3, 0]
    slots = np.asarray(replay.indices_from_bits(bits, jnp.int32(4)))
    state, metrics = jax.jit(dqn.run, static_argnums=2)(state, config, 4)
    np.testing.assert_array_equal(np.asarray(state.buffer.storage.obs[:4, 0]), [0, 1, 0, 1])
    y = np.array([1.5, 1.0, 1.5, 1.0] if n_step == 1 else [0.5, 1.0, 0.5, 1.0])
    assert (slots % 2 == 0).any()  # the batch holds a [0] step, where the two differ
    np.testing.assert_allclose(float(metrics["q_loss"][3]), np.mean((2.0 - y[slots]) ** 2), rtol=1e-6)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("kind, expected", [("two-step", [0.5, 1.0]), ("truncated", [2.0, 2.0])])
def test_three_step_targets_keep_the_probes_q_functions(kind, expected):
    """n-step targets have the same fixed point on the probes: gamma at [0] of the two-step
    probe, and 1 / (1 - gamma) on the truncated one, whose windows must still bootstrap after a
    truncation (a zero discount there would give 1). Where windows stop is tested by hand in
    test_replay.py."""
    config = dqn.Config(
        env_id=f"dqn-probe-{kind}", total_timesteps=4000, num_envs=4, train_frequency=4,
        buffer_size=512, batch_size=32, learning_starts=200, target_update_interval=40,
        hidden_sizes=(16,), learning_rate=3e-3, gamma=0.5, epsilon_decay_steps=1000, n_step=3,
    )
    state, _ = jax.jit(dqn.train)(jax.random.key(0), config)
    q = np.asarray(dqn.make_network(config, 2).apply(state.params, jnp.array([[0.0], [1.0]])))
    observed = [q[0].mean(), q[1].mean()] if kind == "two-step" else [q[1].mean(), q[1].mean()]
    np.testing.assert_allclose(observed, expected, atol=0.05)


def test_one_step_dqn_stores_no_episode_ends_and_n_step_does():
    assert dqn.init(jax.random.key(0), TINY).buffer.storage.done is None
    storage = dqn.init(jax.random.key(0), dataclasses.replace(TINY, n_step=3)).buffer.storage
    chex.assert_shape(storage.done, (TINY.buffer_size,))


@pytest.mark.parametrize("value", [0, -1, 1.5, True])
def test_n_step_refuses_what_is_not_a_positive_integer(value):
    with pytest.raises(ValueError, match="n_step"):
        dqn.Config(n_step=value)
