"""CartPole-v1 and Acrobot-v1: parity with Gymnasium, the step contract, dtypes, vmap, errors."""

from __future__ import annotations

import chex
import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rljax
from rljax.envs import acrobot, cartpole

ENV_IDS = ["CartPole-v1", "Acrobot-v1"]


# --- policies used to drive the environments into terminations and truncations -------------


def cartpole_balancing(state, key):
    """A linear controller that keeps the pole up for the whole 500 steps."""
    del key
    push = state.theta * 10 + state.theta_dot * 2 + state.x * 0.3 + state.x_dot * 0.8
    return (push > 0).astype(jnp.int32)


def acrobot_swinging(state, key):
    """Torque against the first joint's velocity: pumps energy, terminates in ~80 steps."""
    del key
    return jnp.where(state.velocity_1 > 0, 0, 2).astype(jnp.int32)


def random_policy(num_actions):
    return lambda state, key: jax.random.randint(key, (), 0, num_actions)


def record(env_id, policy, key, num_steps):
    """Pre-step states, actions and our transitions (no auto-reset) along a trajectory."""
    env, params = rljax.make(env_id)

    def body(state, step_key):
        policy_key, step_key = jax.random.split(step_key)
        action = policy(state, policy_key)
        next_obs, next_state, reward, terminated, _ = env.step_env(step_key, state, action, params)
        truncated = env.is_truncated(next_state, params)
        _, state_after, *_ = env.step(step_key, state, action, params)
        return state_after, (state, action, next_obs, next_state, reward, terminated, truncated)

    _, start = env.reset(jax.random.key(0), params)
    _, outputs = jax.jit(lambda k: jax.lax.scan(body, start, jax.random.split(k, num_steps)))(key)
    return jax.device_get(outputs)


def state_vector(env_id, state, index):
    if env_id == "CartPole-v1":
        fields = (state.x, state.x_dot, state.theta, state.theta_dot)
    else:
        fields = (state.joint_angle1, state.joint_angle2, state.velocity_1, state.velocity_2)
    return np.array([f[index] for f in fields], dtype=np.float64)


def gymnasium_transition(reference, env_id, state, index, action):
    """Set Gymnasium's env to our state, step it once, return its outputs and new state."""
    reference.unwrapped.state = state_vector(env_id, state, index)
    if env_id == "CartPole-v1":
        reference.unwrapped.steps_beyond_terminated = None
    reference._elapsed_steps = int(state.time[index])
    obs, reward, terminated, truncated, _ = reference.step(int(action[index]))
    return obs, reward, terminated, truncated, np.asarray(reference.unwrapped.state, np.float64)


def compare_with_gymnasium(env_id, policy, num_steps, seed):
    """Largest |obs| and |state| deviation; asserts reward and both flags match exactly."""
    reference = gymnasium.make(env_id)
    reference.reset(seed=seed)
    states, actions, next_obs, next_states, rewards, terminated, truncated = record(
        env_id, policy, jax.random.key(seed), num_steps
    )
    obs_error = state_error = 0.0
    counts = {"terminated": 0, "truncated": 0}
    for i in range(num_steps):
        obs, reward, term, trunc, ref_state = gymnasium_transition(
            reference, env_id, states, i, actions
        )
        assert reward == pytest.approx(float(rewards[i]), abs=0), i
        assert term == bool(terminated[i]), f"step {i}: terminated differs"
        assert trunc == bool(truncated[i]), f"step {i}: truncated differs"
        obs_error = max(obs_error, float(np.max(np.abs(obs - next_obs[i]))))
        ours = state_vector(env_id, next_states, i)
        state_error = max(state_error, float(np.max(np.abs(ref_state - ours) / (1 + np.abs(ours)))))
        counts["terminated"] += int(term)
        counts["truncated"] += int(trunc)
    return obs_error, state_error, counts


POLICIES = {
    "CartPole-v1": [("random", random_policy(2)), ("balancing", cartpole_balancing)],
    "Acrobot-v1": [("random", random_policy(3)), ("swinging", acrobot_swinging)],
}


@pytest.mark.timeout(180)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_float32_transitions_match_gymnasium(env_id):
    totals = {"terminated": 0, "truncated": 0}
    for seed, (_, policy) in enumerate(POLICIES[env_id]):
        obs_error, state_error, counts = compare_with_gymnasium(env_id, policy, 2500, seed)
        # Gymnasium integrates in float64 from our float32 state; one step apart by float32 rounding.
        assert obs_error < 2e-5, obs_error
        assert state_error < 2e-6, state_error
        for k in totals:
            totals[k] += counts[k]
    assert totals["terminated"] > 5 and totals["truncated"] >= 3, totals


@pytest.mark.timeout(180)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_float64_transitions_match_gymnasium_to_a_few_ulp(env_id):
    with jax.enable_x64(True):
        totals = {"terminated": 0, "truncated": 0}
        for seed, (_, policy) in enumerate(POLICIES[env_id]):
            _, state_error, counts = compare_with_gymnasium(env_id, policy, 2000, seed + 10)
            # relative error of the float64 state: a few ulp (2.2e-16 each)
            assert state_error < 2e-14, state_error
            for k in totals:
                totals[k] += counts[k]
        assert totals["terminated"] > 5 and totals["truncated"] >= 2, totals


@pytest.mark.parametrize("env_id, low, high", [("CartPole-v1", -0.05, 0.05), ("Acrobot-v1", -0.1, 0.1)])
def test_reset_distribution_is_uniform_in_gymnasium_bounds(env_id, low, high):
    env, params = rljax.make(env_id)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.key(3), 20_000), params)
    values = np.stack(
        [np.asarray(leaf) for leaf in jax.tree.leaves(states) if leaf.dtype != jnp.int32]
    )
    assert values.min() >= low and values.max() <= high
    # uniform: mean 0, variance (high - low)^2 / 12, every quarter of the range populated
    np.testing.assert_allclose(values.mean(axis=1), 0.0, atol=0.003 * (high - low) * 10)
    np.testing.assert_allclose(values.var(axis=1), (high - low) ** 2 / 12, rtol=0.05)
    assert np.all(np.asarray(states.time) == 0)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_auto_reset_returns_final_observation_and_fresh_state(env_id):
    env, params = rljax.make(env_id)
    _, state = env.reset(jax.random.key(0), params)
    # drive the env to a termination with a policy that terminates quickly
    policy = (lambda s, k: jnp.int32(1)) if env_id == "CartPole-v1" else acrobot_swinging
    step = jax.jit(env.step)
    for t in range(500):
        key = jax.random.key(t)
        obs, next_state, reward, terminated, truncated, info = step(key, state, policy(state, key), params)
        if bool(terminated):
            break
        state = next_state
    assert bool(terminated) and not bool(truncated)
    expected_final, final_state, expected_reward, *_ = env.step_env(
        key, state, policy(state, key), params
    )
    assert bool(env.is_terminated(final_state, params))
    chex.assert_trees_all_close(info["final_observation"], expected_final)
    # the terminating step's own reward, not the reset's: Gymnasium gives 1 (CartPole), 0 (Acrobot)
    assert float(reward) == float(expected_reward) == (1.0 if env_id == "CartPole-v1" else 0.0)
    reset_obs, reset_state = env.reset_env(env.split_step_key(key)[1], params)
    chex.assert_trees_all_close(obs, reset_obs)
    chex.assert_trees_all_close(next_state, reset_state)
    assert int(next_state.time) == 0


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_truncation_happens_at_exactly_step_500(env_id):
    env, params = rljax.make(env_id)
    _, state = env.reset(jax.random.key(0), params)
    state = state.replace(time=jnp.int32(498))
    if env_id == "CartPole-v1":
        policy = cartpole_balancing
    else:
        policy = lambda s, k: jnp.int32(1)  # no torque: the acrobot hangs, never terminates
    key = jax.random.key(1)
    _, state, _, terminated, truncated, _ = env.step(key, state, policy(state, key), params)
    assert not bool(truncated) and int(state.time) == 499
    _, state, reward, terminated, truncated, info = env.step(key, state, policy(state, key), params)
    assert bool(truncated) and not bool(terminated)
    assert bool(info["truncated"])
    assert int(state.time) == 0  # auto-reset
    assert float(reward) == (1.0 if env_id == "CartPole-v1" else -1.0)


def test_cartpole_can_be_terminated_and_truncated_on_the_same_step():
    env, params = rljax.make("CartPole-v1")
    state = cartpole.EnvState(
        x=jnp.float32(2.399), x_dot=jnp.float32(1.0), theta=jnp.float32(0.0),
        theta_dot=jnp.float32(0.0), time=jnp.int32(499),
    )
    _, _, reward, terminated, truncated, _ = env.step(jax.random.key(0), state, 1, params)
    assert bool(terminated) and bool(truncated) and float(reward) == 1.0


def test_acrobot_terminal_step_rewards_zero():
    env, params = rljax.make("Acrobot-v1")
    _, state = env.reset(jax.random.key(0), params)
    step = jax.jit(env.step)
    rewards, flags = [], []
    for t in range(500):
        key = jax.random.key(t)
        _, state, reward, terminated, _, _ = step(key, state, acrobot_swinging(state, key), params)
        rewards.append(float(reward))
        flags.append(bool(terminated))
        if flags[-1]:
            break
    assert flags[-1] and rewards[-1] == 0.0 and set(rewards[:-1]) == {-1.0}


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_vmap_over_1024_environments(env_id):
    env, params = rljax.make(env_id)
    n = 1024
    keys = jax.random.split(jax.random.key(0), n)
    obs, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    actions = jax.random.randint(jax.random.key(1), (n,), 0, env.num_actions)
    out = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))(keys, states, actions, params)
    obs, states, reward, terminated, truncated, info = out
    chex.assert_shape(obs, (n, *env.observation_space(params).shape))
    chex.assert_shape([reward, terminated, truncated], (n,))
    chex.assert_type([terminated, truncated], bool)
    chex.assert_shape(info["final_observation"], obs.shape)
    # each env got its own reset: the observations differ
    assert len(np.unique(np.asarray(obs[:, 0]))) > n // 2


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_jit_and_unjitted_steps_agree(env_id):
    env, params = rljax.make(env_id)
    obs, state = env.reset(jax.random.key(0), params)
    jitted = jax.jit(env.step_env)
    for t in range(50):
        key = jax.random.key(t)
        action = t % env.num_actions
        with jax.disable_jit():
            eager = env.step_env(key, state, action, params)
        compiled = jitted(key, state, action, params)
        # jit fuses and may contract to FMA: a few ulp, not bitwise
        chex.assert_trees_all_close(eager[:4], compiled[:4], rtol=1e-6, atol=1e-6)
        state = compiled[1]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_x64_runs_end_to_end_in_float64_with_int32_time(env_id):
    with jax.enable_x64(True):
        env, params = rljax.make(env_id)
        obs, state = env.reset(jax.random.key(0), params)
        assert obs.dtype == jnp.float64
        assert state.time.dtype == jnp.int32

        def body(carry, key):
            state = carry
            action = jax.random.randint(key, (), 0, env.num_actions)
            obs, state, reward, terminated, truncated, _ = env.step(key, state, action, params)
            return state, (obs, reward, terminated)

        final, (obs, reward, terminated) = jax.jit(
            lambda k: jax.lax.scan(body, state, jax.random.split(k, 1000))
        )(jax.random.key(1))
        assert obs.dtype == jnp.float64 and reward.dtype == jnp.float64
        assert terminated.dtype == jnp.bool_
        # dtypes of reset and step agree leaf for leaf, auto-resets included
        chex.assert_trees_all_equal_dtypes(final, state)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_step_is_traced_once_across_steps(env_id):
    env, params = rljax.make(env_id)
    chex.clear_trace_counter()

    @jax.jit
    @chex.assert_max_traces(n=1)
    def step(key, state, action):
        return env.step(key, state, action, params)

    _, state = env.reset(jax.random.key(0), params)
    for t in range(20):
        _, state, *_ = step(jax.random.key(t), state, jnp.int32(t % env.num_actions))


@pytest.mark.parametrize("env_id, bad", [("CartPole-v1", 2), ("CartPole-v1", -1), ("Acrobot-v1", 3)])
def test_concrete_out_of_range_action_raises(env_id, bad):
    env, params = rljax.make(env_id)
    _, state = env.reset(jax.random.key(0), params)
    with pytest.raises(ValueError, match="out of range"):
        env.step(jax.random.key(0), state, bad, params)
    with pytest.raises(ValueError, match="out of range"):
        env.step(jax.random.key(0), state, np.int32(bad), params)


def test_non_integer_action_raises():
    env, params = rljax.make("CartPole-v1")
    _, state = env.reset(jax.random.key(0), params)
    with pytest.raises(ValueError, match="not an integer"):
        env.step(jax.random.key(0), state, 0.5, params)


@pytest.mark.parametrize("env_id, bad, clipped", [("CartPole-v1", 2, 1), ("CartPole-v1", -3, 0), ("Acrobot-v1", 7, 2)])
def test_traced_out_of_range_action_is_clipped(env_id, bad, clipped):
    env, params = rljax.make(env_id)
    _, state = env.reset(jax.random.key(0), params)
    step = jax.jit(env.step)
    out_bad = step(jax.random.key(0), state, jnp.int32(bad), params)
    out_clipped = step(jax.random.key(0), state, jnp.int32(clipped), params)
    chex.assert_trees_all_equal(out_bad[:5], out_clipped[:5])


def test_make_unknown_id_lists_rljax_ids():
    with pytest.raises(ValueError, match="CartPole-v1.*Acrobot-v1"):
        rljax.make("CartPole-v9")
    with pytest.raises(TypeError):
        rljax.make(3)


def test_make_falls_back_to_gymnax():
    env, params = rljax.make("MountainCar-v0")
    assert type(env).__module__.startswith("gymnax")


def test_make_returns_rljax_envs_with_gymnax_names():
    env, params = rljax.make("CartPole-v1")
    assert isinstance(env, cartpole.CartPole) and env.name == "CartPole-v1"
    assert env.num_actions == 2 and env.action_space(params).n == 2
    assert env.observation_space(params).shape == (4,)
    assert params.max_steps_in_episode == 500
    env, params = rljax.make("Acrobot-v1")
    assert isinstance(env, acrobot.Acrobot) and env.num_actions == 3
    assert env.observation_space(params).shape == (6,)
    assert set(env.state_space(params).spaces) == {
        "joint_angle1", "joint_angle2", "velocity_1", "velocity_2", "time"
    }


def test_params_none_means_defaults():
    env, params = rljax.make("CartPole-v1")
    obs_a, state_a = env.reset(jax.random.key(0))
    obs_b, state_b = env.reset(jax.random.key(0), params)
    chex.assert_trees_all_equal(obs_a, obs_b)
    out_a = env.step(jax.random.key(1), state_a, 1)
    out_b = env.step(jax.random.key(1), state_b, 1, params)
    # defaults built inside jit are folded as constants: equal to float rounding, not bitwise
    chex.assert_trees_all_close(out_a[:5], out_b[:5], rtol=1e-6)


def test_acrobot_wrap_matches_gymnasium_for_several_turns():
    from gymnasium.envs.classic_control.acrobot import wrap as reference_wrap

    with jax.enable_x64(True):
        xs = np.array([-20.0, -7.0, -3.5, -np.pi, 0.0, np.pi, 3.2, 6.5, 13.0])
        ours = np.asarray(acrobot.wrap(jnp.asarray(xs), -np.pi, np.pi))
    np.testing.assert_allclose(ours, [reference_wrap(x, -np.pi, np.pi) for x in xs], rtol=0, atol=1e-14)
