"""Pendulum-v1, MountainCar-v0, MountainCarContinuous-v0: parity with Gymnasium transition by
transition (float32 and float64), reset distributions, time limits, auto-reset, the action rules,
vmap, jit, and the env-with-spaces helper."""

from __future__ import annotations

import math

import chex
import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.wrappers import ClipAction, TimeLimit
from gymnax.environments import spaces
from scipy import stats

import rljax
from rljax.envs import continuous_mountain_car, mountain_car, pendulum

ENV_IDS = ["Pendulum-v1", "MountainCar-v0", "MountainCarContinuous-v0"]
STEP_LIMITS = {"Pendulum-v1": 200, "MountainCar-v0": 200, "MountainCarContinuous-v0": 999}
STATE_FIELDS = {
    "Pendulum-v1": ("theta", "theta_dot"),
    "MountainCar-v0": ("position", "velocity"),
    "MountainCarContinuous-v0": ("position", "velocity"),
}
BOX_IDS = {"Pendulum-v1", "MountainCarContinuous-v0"}


# --- policies: random ones (out-of-range Box values included) and structured ones that reach
# --- the goal, saturate the speed limits and hit the left wall ------------------------------


def box_random(low, high):
    return lambda state, key: jax.random.uniform(key, (1,), minval=low, maxval=high)


def pendulum_pumping(state, key):
    """Full torque along the velocity: pumps energy until the speed limit (8 rad/s) clips it;
    2.5 N m is out of range, so the clip rule is exercised on every step."""
    del key
    return jnp.where(state.theta_dot >= 0, 2.5, -2.5)[None]


def mountain_car_following(state, key):
    """Push the way the car moves: reaches the goal in about 100 steps, via the left wall."""
    del key
    return jnp.where(state.velocity >= 0, 2, 0).astype(jnp.int32)


def continuous_following(state, key):
    """Force -1.3 (clipped to -1) when the car moves left, 0.5 when it moves right: swings hard
    enough to hit the left wall on the way to the goal."""
    del key
    return jnp.where(state.velocity >= 0, 0.5, -1.3)[None]


def discrete_random(num_actions):
    return lambda state, key: jax.random.randint(key, (), 0, num_actions)


# (name, policy, number of transitions): enough for several terminations and truncations.
POLICIES = {
    "Pendulum-v1": [("random[-3, 3]", box_random(-3.0, 3.0), 1200), ("pumping", pendulum_pumping, 1000)],
    "MountainCar-v0": [("random", discrete_random(3), 1000), ("following", mountain_car_following, 1000)],
    "MountainCarContinuous-v0": [
        ("random[-1.5, 1.5]", box_random(-1.5, 1.5), 3000),
        ("following", continuous_following, 1000),
    ],
}


def record(env, params, policy, key, num_steps):
    """Pre-step states, actions and our transitions (before auto-reset) along a trajectory that
    auto-resets as `env.step` does."""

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
    return np.array([getattr(state, f)[index] for f in STATE_FIELDS[env_id]], dtype=np.float64)


def make_reference(env_id):
    """Gymnasium's env; Box envs under ClipAction, which is rljax's documented action rule."""
    reference = gymnasium.make(env_id)
    return ClipAction(reference) if env_id in BOX_IDS else reference


def time_limit_of(reference):
    wrapper = reference
    while not isinstance(wrapper, TimeLimit):
        wrapper = wrapper.env
    return wrapper


def gymnasium_transition(reference, env_id, state, index, action):
    """Set Gymnasium's env to our state, step it once, return its outputs and new state."""
    reference.unwrapped.state = state_vector(env_id, state, index)
    time_limit_of(reference)._elapsed_steps = int(state.time[index])
    if env_id in BOX_IDS:
        gym_action = np.asarray(action[index]).reshape(1)  # our dtype: float32, or float64 under x64
    else:
        gym_action = int(action[index])
    obs, reward, terminated, truncated, _ = reference.step(gym_action)
    return obs, reward, terminated, truncated, np.asarray(reference.unwrapped.state, np.float64)


def compare_with_gymnasium(env_id, policy, num_steps, seed, env=None, params=None):
    """Largest relative deviation |ref - ours| / (1 + |ours|) of the observation, the state and
    the reward; asserts both flags match exactly.

    `env`/`params` default to `rljax.make(env_id)` (another implementation can be passed).
    Returns (errors dict, counts of terminated / truncated / left-wall stops).
    """
    if env is None:
        env, params = rljax.make(env_id)
    reference = make_reference(env_id)
    reference.reset(seed=seed)
    states, actions, next_obs, next_states, rewards, terminated, truncated = record(
        env, params, policy, jax.random.key(seed), num_steps
    )
    errors = {"obs": 0.0, "state": 0.0, "reward": 0.0}
    counts = {"terminated": 0, "truncated": 0, "wall": 0}
    for i in range(num_steps):
        obs, reward, term, trunc, ref_state = gymnasium_transition(reference, env_id, states, i, actions)
        assert term == bool(terminated[i]), f"step {i}: terminated differs"
        assert trunc == bool(truncated[i]), f"step {i}: truncated differs"
        ours = state_vector(env_id, next_states, i)
        errors["obs"] = max(errors["obs"], float(np.max(np.abs(obs - next_obs[i]) / (1 + np.abs(next_obs[i])))))
        errors["state"] = max(errors["state"], float(np.max(np.abs(ref_state - ours) / (1 + np.abs(ours)))))
        errors["reward"] = max(errors["reward"], abs(float(reward) - float(rewards[i])) / (1 + abs(float(reward))))
        counts["terminated"] += int(term)
        counts["truncated"] += int(trunc)
        # the left wall stopped the car (float32 compare: one Gymnasium env stores float32)
        counts["wall"] += int(env_id != "Pendulum-v1" and np.float32(ref_state[0]) == np.float32(-1.2)
                              and ref_state[1] == 0.0 and states.velocity[i] < 0)
    return errors, counts


# Relative to 1 + |state|: a few float64 ulp (2.2e-16 each). Gymnasium's MountainCarContinuous
# stores its state as float32 after every step, so against float64 it agrees only to float32
# rounding (half an ulp: 6e-8 relative).
X64_STATE_TOLERANCE = {"Pendulum-v1": 1e-15, "MountainCar-v0": 1e-15, "MountainCarContinuous-v0": 1.2e-7}


def check_flag_counts(env_id, totals):
    if env_id == "Pendulum-v1":
        assert totals["terminated"] == 0 and totals["truncated"] >= 5, totals
    else:
        assert totals["terminated"] >= 5 and totals["truncated"] >= 2 and totals["wall"] >= 1, totals


@pytest.mark.timeout(120)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_float32_transitions_match_gymnasium(env_id):
    totals = {"terminated": 0, "truncated": 0, "wall": 0}
    for seed, (_, policy, steps) in enumerate(POLICIES[env_id]):
        errors, counts = compare_with_gymnasium(env_id, policy, steps, seed)
        # Gymnasium steps in float64 from our float32 state: one float32 rounding apart.
        assert errors["obs"] < 2e-5, errors
        assert errors["state"] < 2e-6, errors
        assert errors["reward"] < 2e-6, errors
        for k in totals:
            totals[k] += counts[k]
    check_flag_counts(env_id, totals)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_float64_transitions_match_gymnasium_to_a_few_ulp(env_id):
    with jax.enable_x64(True):
        totals = {"terminated": 0, "truncated": 0, "wall": 0}
        for seed, (_, policy, steps) in enumerate(POLICIES[env_id]):
            errors, counts = compare_with_gymnasium(env_id, policy, steps, seed + 10)
            assert errors["state"] < X64_STATE_TOLERANCE[env_id], errors
            assert errors["reward"] < 1e-14, errors
            assert errors["obs"] < 1.2e-7, errors  # Gymnasium's observations are float32
            for k in totals:
                totals[k] += counts[k]
        check_flag_counts(env_id, totals)


# --- reset distributions ----------------------------------------------------------------------

RESET_BOUNDS = {  # Gymnasium's: field -> (low, high); high == low means a constant
    "Pendulum-v1": {"theta": (-math.pi, math.pi), "theta_dot": (-1.0, 1.0)},
    "MountainCar-v0": {"position": (-0.6, -0.4), "velocity": (0.0, 0.0)},
    "MountainCarContinuous-v0": {"position": (-0.6, -0.4), "velocity": (0.0, 0.0)},
}


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_reset_distribution_is_gymnasiums(env_id):
    env, params = rljax.make(env_id)
    keys = jax.random.split(jax.random.key(3), 20_000)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    reference = gymnasium.make(env_id).unwrapped
    samples = []
    for seed in range(2000):
        reference.reset(seed=seed)
        samples.append(np.asarray(reference.state, np.float64))
    samples = np.stack(samples)
    for column, (field, (low, high)) in enumerate(RESET_BOUNDS[env_id].items()):
        values = np.asarray(getattr(states, field), np.float64)
        if low == high:
            assert np.all(values == low) and np.all(samples[:, column] == low), field
            continue
        assert values.min() >= low and values.max() <= high, field
        np.testing.assert_allclose(values.mean(), (low + high) / 2, atol=0.02 * (high - low))
        np.testing.assert_allclose(values.var(), (high - low) ** 2 / 12, rtol=0.05)
        # and the same distribution as Gymnasium's own resets
        assert stats.ks_2samp(values, samples[:, column]).pvalue > 1e-3, field
    assert np.all(np.asarray(states.time) == 0)
    if env_id == "Pendulum-v1":
        assert np.all(np.asarray(states.last_u) == 0)


# --- time limits and auto-reset ---------------------------------------------------------------


def resting_action(env_id):
    """An action that never terminates from a resting reset state."""
    return {"Pendulum-v1": jnp.zeros(1), "MountainCar-v0": 1, "MountainCarContinuous-v0": jnp.zeros(1)}[env_id]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_truncation_happens_at_exactly_the_step_limit(env_id):
    limit = STEP_LIMITS[env_id]
    env, params = rljax.make(env_id)
    assert params.max_steps_in_episode == limit
    _, state = env.reset(jax.random.key(0), params)
    state = state.replace(time=jnp.int32(limit - 2))
    action, key = resting_action(env_id), jax.random.key(1)
    _, state, _, terminated, truncated, _ = env.step(key, state, action, params)
    assert not bool(truncated) and not bool(terminated) and int(state.time) == limit - 1
    expected_final = env.step_env(key, state, action, params)[0]
    _, state, _, terminated, truncated, info = env.step(key, state, action, params)
    assert bool(truncated) and not bool(terminated) and bool(info["truncated"])
    chex.assert_trees_all_close(info["final_observation"], expected_final)
    assert int(state.time) == 0  # auto-reset


def test_truncation_step_count_matches_gymnasium_time_limit():
    # independent check of the limits: count Gymnasium's own steps until truncation
    for env_id, limit in STEP_LIMITS.items():
        reference = gymnasium.make(env_id)
        reference.reset(seed=0)
        action = 1 if env_id == "MountainCar-v0" else np.zeros(1, np.float32)
        steps = 1
        while not reference.step(action)[3]:
            steps += 1
        assert steps == limit, env_id


@pytest.mark.parametrize("env_id, policy", [
    ("MountainCar-v0", mountain_car_following),
    ("MountainCarContinuous-v0", continuous_following),
])
def test_auto_reset_returns_final_observation_and_fresh_state(env_id, policy):
    env, params = rljax.make(env_id)
    _, state = env.reset(jax.random.key(0), params)
    step = jax.jit(env.step)
    for t in range(500):
        key = jax.random.key(t)
        obs, next_state, reward, terminated, truncated, info = step(key, state, policy(state, key), params)
        if bool(terminated):
            break
        state = next_state
    assert bool(terminated) and not bool(truncated)
    expected_final, *_ = env.step_env(key, state, policy(state, key), params)
    assert float(expected_final[0]) >= params.goal_position
    chex.assert_trees_all_close(info["final_observation"], expected_final)
    reset_obs, reset_state = env.reset_env(env.split_step_key(key)[1], params)
    chex.assert_trees_all_close(obs, reset_obs)
    chex.assert_trees_all_close(next_state, reset_state)
    assert int(next_state.time) == 0
    if env_id == "MountainCarContinuous-v0":
        assert float(reward) == pytest.approx(100.0 - 0.1 * 0.5**2, abs=1e-5)  # goal bonus, force
    else:
        assert float(reward) == -1.0


# --- action rules -----------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [3, -1, np.int32(5)])
def test_mountain_car_concrete_out_of_range_action_raises(bad):
    env, params = rljax.make("MountainCar-v0")
    _, state = env.reset(jax.random.key(0), params)
    with pytest.raises(ValueError, match="out of range"):
        env.step(jax.random.key(0), state, bad, params)
    with pytest.raises(ValueError, match="not an integer"):
        env.step(jax.random.key(0), state, 0.5, params)


@pytest.mark.parametrize("bad, clipped", [(7, 2), (-3, 0)])
def test_mountain_car_traced_out_of_range_action_is_clipped(bad, clipped):
    env, params = rljax.make("MountainCar-v0")
    _, state = env.reset(jax.random.key(0), params)
    step = jax.jit(env.step)
    out_bad = step(jax.random.key(0), state, jnp.int32(bad), params)
    out_clipped = step(jax.random.key(0), state, jnp.int32(clipped), params)
    chex.assert_trees_all_equal(out_bad[:5], out_clipped[:5])


@pytest.mark.parametrize("env_id, bad, bound", [
    ("Pendulum-v1", 5.0, 2.0), ("Pendulum-v1", -9.0, -2.0),
    ("MountainCarContinuous-v0", 3.0, 1.0), ("MountainCarContinuous-v0", -1.5, -1.0),
])
def test_box_actions_are_clipped_to_the_bounds_concrete_and_traced(env_id, bad, bound):
    env, params = rljax.make(env_id)
    _, state = env.reset(jax.random.key(0), params)
    key = jax.random.key(0)
    clipped = env.step(key, state, jnp.array([bound]), params)
    # concrete: no error, the same transition (reward included) as at the bound
    chex.assert_trees_all_equal(env.step(key, state, np.array([bad]), params)[:5], clipped[:5])
    # traced: the same
    traced = jax.jit(env.step)(key, state, jnp.array([bad]), params)
    chex.assert_trees_all_close(traced[:5], clipped[:5], rtol=1e-6, atol=1e-7)
    low, high = env.action_bounds(params)
    space = env.action_space(params)
    assert float(space.low) == low and float(space.high) == high and space.shape == (1,)


def test_continuous_mountain_car_charges_the_clipped_action():
    # Gymnasium's bare env would charge 0.1 * 3^2 = 0.9; rljax charges the clipped 0.1 * 1^2
    env, params = rljax.make("MountainCarContinuous-v0")
    _, state = env.reset(jax.random.key(0), params)
    _, _, reward, *_ = env.step(jax.random.key(0), state, jnp.array([3.0]), params)
    assert float(reward) == pytest.approx(-0.1, rel=1e-6)


@pytest.mark.parametrize("env_id", sorted(BOX_IDS))
def test_box_action_of_wrong_size_or_not_finite_raises(env_id):
    env, params = rljax.make(env_id)
    _, state = env.reset(jax.random.key(0), params)
    with pytest.raises(ValueError, match="float\\[1\\]"):
        env.step(jax.random.key(0), state, np.zeros(2), params)
    with pytest.raises(ValueError, match="finite"):
        env.step(jax.random.key(0), state, np.array([np.nan]), params)
    # a scalar is the same action as float[1]
    chex.assert_trees_all_equal(
        env.step(jax.random.key(0), state, 0.5, params)[:5],
        env.step(jax.random.key(0), state, np.array([0.5]), params)[:5],
    )


def test_pendulum_reward_uses_the_clipped_torque_and_the_normalised_angle():
    # by hand: theta = 2 pi + 0.5 normalises to 0.5; torque 10 clips to 2
    env, params = rljax.make("Pendulum-v1")
    with jax.enable_x64(True):
        state = pendulum.EnvState(
            theta=jnp.float64(2 * math.pi + 0.5), theta_dot=jnp.float64(1.0),
            last_u=jnp.float64(0.0), time=jnp.int32(0),
        )
        _, new_state, reward, *_ = env.step_env(jax.random.key(0), state, jnp.array([10.0]), params)
        assert float(reward) == pytest.approx(-(0.5**2 + 0.1 * 1.0 + 0.001 * 4.0), rel=1e-12)
        expected_thdot = 1.0 + (15.0 * math.sin(2 * math.pi + 0.5) + 3.0 * 2.0) * 0.05
        assert float(new_state.theta_dot) == pytest.approx(expected_thdot, rel=1e-12)
        assert float(new_state.last_u) == 2.0


# --- batching, compilation, dtypes ------------------------------------------------------------


def sample_actions(env, params, key, n):
    space = env.action_space(params)
    if isinstance(space, spaces.Discrete):
        return jax.random.randint(key, (n,), 0, space.n)
    return jax.random.uniform(key, (n, 1), minval=space.low, maxval=space.high)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_vmap_over_1024_environments(env_id):
    env, params = rljax.make(env_id)
    n = 1024
    keys = jax.random.split(jax.random.key(0), n)
    obs, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    actions = sample_actions(env, params, jax.random.key(1), n)
    out = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))(keys, states, actions, params)
    obs, states, reward, terminated, truncated, info = out
    chex.assert_shape(obs, (n, *env.observation_space(params).shape))
    chex.assert_shape([reward, terminated, truncated], (n,))
    chex.assert_type([terminated, truncated], bool)
    chex.assert_shape(info["final_observation"], obs.shape)
    assert len(np.unique(np.asarray(obs[:, 0]))) > n // 2


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_vmapped_step_equals_the_single_step(env_id):
    env, params = rljax.make(env_id)
    n = 16
    keys = jax.random.split(jax.random.key(0), n)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    actions = sample_actions(env, params, jax.random.key(1), n)
    batched = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))(keys, states, actions, params)
    for i in (0, 7, 15):
        single = env.step(keys[i], jax.tree.map(lambda x: x[i], states), actions[i], params)
        chex.assert_trees_all_close(
            single[:5], jax.tree.map(lambda x: x[i], batched[:5]), rtol=1e-6, atol=1e-7
        )


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_jit_and_unjitted_steps_agree(env_id):
    env, params = rljax.make(env_id)
    _, state = env.reset(jax.random.key(0), params)
    jitted = jax.jit(env.step_env)
    actions = sample_actions(env, params, jax.random.key(2), 50)
    for t in range(50):
        key = jax.random.key(t)
        with jax.disable_jit():
            eager = env.step_env(key, state, actions[t], params)
        compiled = jitted(key, state, actions[t], params)
        chex.assert_trees_all_close(eager[:4], compiled[:4], rtol=1e-6, atol=1e-7)
        state = compiled[1]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_x64_runs_end_to_end_in_float64_with_int32_time(env_id):
    with jax.enable_x64(True):
        env, params = rljax.make(env_id)
        obs, state = env.reset(jax.random.key(0), params)
        assert obs.dtype == jnp.float64 and state.time.dtype == jnp.int32

        def body(state, key):
            action = sample_actions(env, params, key, 1)[0]
            obs, state, reward, terminated, truncated, _ = env.step(key, state, action, params)
            return state, (obs, reward, terminated, truncated)

        final, (obs, reward, terminated, truncated) = jax.jit(
            lambda k: jax.lax.scan(body, state, jax.random.split(k, 1000))
        )(jax.random.key(1))
        assert obs.dtype == jnp.float64 and reward.dtype == jnp.float64
        assert terminated.dtype == jnp.bool_ and truncated.dtype == jnp.bool_
        assert bool(truncated.any())  # an auto-reset happened inside the scan
        chex.assert_trees_all_equal_dtypes(final, state)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_float32_by_default(env_id):
    env, params = rljax.make(env_id)
    obs, state = env.reset(jax.random.key(0), params)
    action = sample_actions(env, params, jax.random.key(1), 1)[0]
    obs, state, reward, *_ = env.step(jax.random.key(0), state, action, params)
    assert obs.dtype == jnp.float32 and reward.dtype == jnp.float32
    assert state.time.dtype == jnp.int32


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_step_is_traced_once_across_steps(env_id):
    env, params = rljax.make(env_id)
    chex.clear_trace_counter()

    @jax.jit
    @chex.assert_max_traces(n=1)
    def step(key, state, action):
        return env.step(key, state, action, params)

    _, state = env.reset(jax.random.key(0), params)
    actions = sample_actions(env, params, jax.random.key(2), 20)
    for t in range(20):
        _, state, *_ = step(jax.random.key(t), state, actions[t])


# --- make and the env-with-spaces helper --------------------------------------------------------


@pytest.mark.parametrize("env_id, cls, obs_shape, action_space", [
    ("Pendulum-v1", pendulum.Pendulum, (3,), spaces.Box),
    ("MountainCar-v0", mountain_car.MountainCar, (2,), spaces.Discrete),
    ("MountainCarContinuous-v0", continuous_mountain_car.ContinuousMountainCar, (2,), spaces.Box),
])
def test_make_returns_rljax_envs_with_gymnax_names(env_id, cls, obs_shape, action_space):
    env, params = rljax.make(env_id)
    assert isinstance(env, cls) and env.name == env_id
    assert env_id in rljax.envs.known_ids()
    assert env.observation_space(params).shape == obs_shape
    assert isinstance(env.action_space(params), action_space)
    reference = gymnasium.make(env_id)
    assert env.observation_space(params).shape == reference.observation_space.shape
    np.testing.assert_allclose(env.observation_space(params).low, reference.observation_space.low)
    np.testing.assert_allclose(env.observation_space(params).high, reference.observation_space.high)
    if action_space is spaces.Box:
        np.testing.assert_allclose(env.action_space(params).low, reference.action_space.low)
        np.testing.assert_allclose(env.action_space(params).high, reference.action_space.high)
    else:
        assert env.action_space(params).n == reference.action_space.n == env.num_actions


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Acrobot-v1", "FrozenLake-v1", *ENV_IDS])
def test_make_env_info_returns_env_params_and_spaces(env_id):
    info = rljax.envs.make_env_info(env_id)
    env, params = rljax.make(env_id)
    assert type(info.env) is type(env)
    chex.assert_trees_all_equal(info.params, params)
    assert info.observation_space.shape == env.observation_space(params).shape
    reference = gymnasium.make(env_id)
    assert info.observation_space.shape == reference.observation_space.shape
    if isinstance(reference.action_space, gymnasium.spaces.Discrete):
        assert isinstance(info.action_space, spaces.Discrete)
        assert info.action_space.n == reference.action_space.n
    else:
        assert isinstance(info.action_space, spaces.Box)
        assert info.action_space.shape == reference.action_space.shape
        np.testing.assert_allclose(info.action_space.low, reference.action_space.low)
        np.testing.assert_allclose(info.action_space.high, reference.action_space.high)


def test_make_env_info_errors_like_make():
    with pytest.raises(ValueError, match="Pendulum-v1"):
        rljax.envs.make_env_info("Pendulum-v9")
    with pytest.raises(TypeError):
        rljax.envs.make_env_info(None)
