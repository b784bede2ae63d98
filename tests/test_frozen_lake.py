"""FrozenLake-v1 against Gymnasium's toy_text/frozen_lake.py: table, steps, time limit."""

from __future__ import annotations

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.envs.toy_text.utils import categorical_sample

import rljax
from rljax.envs import frozen_lake
from rljax.envs.frozen_lake import DOWN, LEFT, RIGHT, UP, FrozenLake

MAP_CASES = [("4x4", True), ("4x4", False), ("8x8", True), ("8x8", False)]


def gymnasium_env(map_name: str, is_slippery: bool, **kwargs):
    """Gymnasium's registered env with its TimeLimit: FrozenLake-v1 (4x4), FrozenLake8x8-v1."""
    env_id = "FrozenLake-v1" if map_name == "4x4" else "FrozenLake8x8-v1"
    return gym.make(env_id, is_slippery=is_slippery, **kwargs)


def assert_table_equals_gymnasium(params, reference_P, num_states: int) -> None:
    probs = np.asarray(params.transition_probs)
    next_state = np.asarray(params.transition_next_state)
    reward = np.asarray(params.transition_reward)
    terminal = np.asarray(params.transition_terminal)
    assert probs.shape == (num_states, 4, frozen_lake.NUM_OUTCOMES)
    for s in range(num_states):
        for a in range(4):
            entries = reference_P[s][a]
            for k, (p, s_next, r, done) in enumerate(entries):
                assert probs[s, a, k] == np.float32(p), (s, a, k)
                assert next_state[s, a, k] == s_next, (s, a, k)
                assert reward[s, a, k] == r, (s, a, k)
                assert terminal[s, a, k] == done, (s, a, k)
            # Padding entries can never be sampled.
            assert np.all(probs[s, a, len(entries):] == 0.0), (s, a)


@pytest.mark.parametrize("map_name, is_slippery", MAP_CASES)
def test_transition_table_is_gymnasiums_P_for_every_state_and_action(map_name, is_slippery):
    _, params = rljax.make("FrozenLake-v1", map_name=map_name, is_slippery=is_slippery)
    reference = gymnasium_env(map_name, is_slippery).unwrapped
    assert_table_equals_gymnasium(params, reference.P, reference.observation_space.n)
    # And the float64 numpy table reproduces Gymnasium's probabilities bit for bit.
    table = frozen_lake.build_table(np.asarray(params.desc), is_slippery)
    for s in range(reference.observation_space.n):
        for a in range(4):
            entries = reference.P[s][a]
            assert table.num_entries[s, a] == len(entries)
            assert [float(p) for p in table.probs[s, a, : len(entries)]] == [e[0] for e in entries]


def test_transition_table_follows_success_rate_reward_schedule_and_custom_maps():
    desc = ["SFH", "FFF", "HFG"]
    kwargs = dict(desc=desc, is_slippery=True, success_rate=0.75, reward_schedule=(2, -1, 0.5))
    _, params = rljax.make("FrozenLake-v1", **kwargs)
    reference = gym.make("FrozenLake-v1", **kwargs).unwrapped
    assert_table_equals_gymnasium(params, reference.P, 9)


@pytest.mark.parametrize("map_name, is_slippery", MAP_CASES)
def test_make_gives_the_map_the_limit_and_a_discrete_observation(map_name, is_slippery):
    env, params = rljax.make("FrozenLake-v1", map_name=map_name, is_slippery=is_slippery)
    reference = gymnasium_env(map_name, is_slippery)
    size = 4 if map_name == "4x4" else 8
    assert params.max_steps_in_episode == reference.spec.max_episode_steps
    assert env.observation_space(params).n == size * size == env.num_states
    assert env.num_actions == env.action_space(params).n == 4
    letters = np.asarray(reference.unwrapped.desc).astype(str)
    codes = {"S": 0, "F": 1, "H": 2, "G": 3}
    np.testing.assert_array_equal(np.asarray(params.desc), np.vectorize(codes.get)(letters))
    assert bool(params.is_slippery) == is_slippery


def test_make_default_is_the_slippery_4x4_lake_with_100_steps():
    env, params = rljax.make("FrozenLake-v1")
    assert isinstance(env, FrozenLake)
    assert env.num_states == 16 and bool(params.is_slippery)
    assert params.max_steps_in_episode == 100
    assert rljax.envs.is_known("FrozenLake-v1")


def test_reset_starts_in_state_zero_with_an_int32_scalar_observation():
    env, params = rljax.make("FrozenLake-v1", map_name="8x8")
    keys = jax.random.split(jax.random.key(0), 8)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    assert obs.dtype == jnp.int32 and obs.shape == (8,)
    np.testing.assert_array_equal(obs, 0)
    np.testing.assert_array_equal(state.time, 0)


@pytest.mark.parametrize("map_name", ["4x4", "8x8"])
def test_deterministic_step_matches_gymnasium_from_every_state(map_name):
    env, params = rljax.make("FrozenLake-v1", map_name=map_name, is_slippery=False)
    reference = gymnasium_env(map_name, False).unwrapped
    reference.reset(seed=0)
    num_states = env.num_states
    states = jnp.repeat(jnp.arange(num_states, dtype=jnp.int32), 4)
    actions = jnp.tile(jnp.arange(4, dtype=jnp.int32), num_states)
    env_state = frozen_lake.EnvState(pos=states, time=jnp.zeros_like(states))
    keys = jax.random.split(jax.random.key(1), states.shape[0])
    _, _, reward, terminated, truncated, info = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
        keys, env_state, actions, params
    )
    reached, reward, terminated, truncated = map(
        np.asarray, (info["final_observation"], reward, terminated, truncated)
    )
    for i, (s, a) in enumerate(zip(np.asarray(states), np.asarray(actions))):
        if reference.desc.ravel()[s] in b"HG":
            continue  # an episode never acts from a hole or the goal (it has auto-reset)
        reference.s = int(s)
        obs_ref, reward_ref, terminated_ref, truncated_ref, _ = reference.step(int(a))
        assert int(reached[i]) == obs_ref, (s, a)
        assert float(reward[i]) == reward_ref, (s, a)
        assert bool(terminated[i]) == terminated_ref, (s, a)
        assert bool(truncated[i]) == truncated_ref, (s, a)


def test_slippery_step_frequencies_match_the_table():
    env, params = rljax.make("FrozenLake-v1")
    num_samples = 4000
    states = jnp.repeat(jnp.arange(16, dtype=jnp.int32), 4 * num_samples)
    actions = jnp.tile(jnp.repeat(jnp.arange(4, dtype=jnp.int32), num_samples), 16)
    env_state = frozen_lake.EnvState(pos=states, time=jnp.zeros_like(states))
    keys = jax.random.split(jax.random.key(2), states.shape[0])
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    _, _, _, _, _, info = step(keys, env_state, actions, params)
    reached = np.asarray(info["final_observation"]).reshape(16, 4, num_samples)
    reference = gymnasium_env("4x4", True).unwrapped
    for s in range(16):
        for a in range(4):
            expected = np.zeros(16)
            for p, s_next, _, _ in reference.P[s][a]:
                expected[s_next] += p
            observed = np.bincount(reached[s, a], minlength=16) / num_samples
            tolerance = 5 * np.sqrt(expected * (1 - expected) / num_samples) + 1e-12
            assert np.all(np.abs(observed - expected) <= tolerance), (s, a, observed, expected)


def test_sampling_rule_picks_the_same_outcome_as_gymnasium_for_the_same_uniform_number():
    class FixedUniform:
        def __init__(self, u):
            self.u = u

        def random(self):
            return self.u

    _, params = rljax.make("FrozenLake-v1", success_rate=0.5)
    reference = gym.make("FrozenLake-v1", success_rate=0.5).unwrapped
    grid = np.linspace(0.0, 1.0, 41, endpoint=False)
    pick = jax.jit(jax.vmap(frozen_lake.inverse_cdf_index, in_axes=(0, None)))
    for s in (0, 6, 14):
        for a in range(4):
            ours = np.asarray(pick(jnp.asarray(grid, jnp.float32), params.transition_probs[s, a]))
            probs = [e[0] for e in reference.P[s][a]]
            theirs = [categorical_sample(probs, FixedUniform(u)) for u in grid]
            np.testing.assert_array_equal(ours, theirs)


def test_walking_into_a_hole_terminates_with_zero_reward_and_auto_resets():
    env, params = rljax.make("FrozenLake-v1", is_slippery=False)
    _, state = env.reset(jax.random.key(0), params)
    obs, state, reward, terminated, truncated, _ = env.step(jax.random.key(1), state, RIGHT, params)
    assert int(obs) == 1 and not bool(terminated)
    obs, state, reward, terminated, truncated, info = env.step(
        jax.random.key(2), state, DOWN, params
    )
    assert int(info["final_observation"]) == 5  # the hole at (1, 1)
    assert float(reward) == 0.0 and bool(terminated) and not bool(truncated)
    assert int(obs) == 0 and int(state.time) == 0


def test_reaching_the_goal_gives_reward_one_and_matches_gymnasium_step_by_step():
    env, params = rljax.make("FrozenLake-v1", is_slippery=False)
    reference = gymnasium_env("4x4", False)
    reference.reset(seed=0)
    _, state = env.reset(jax.random.key(0), params)
    path = [DOWN, DOWN, RIGHT, RIGHT, DOWN, RIGHT]
    for i, action in enumerate(path):
        obs, state, reward, terminated, truncated, info = env.step(
            jax.random.key(i), state, action, params
        )
        obs_ref, reward_ref, terminated_ref, truncated_ref, _ = reference.step(action)
        assert int(info["final_observation"]) == obs_ref
        assert (float(reward), bool(terminated), bool(truncated)) == (
            reward_ref,
            terminated_ref,
            truncated_ref,
        )
    assert obs_ref == 15 and reward_ref == 1 and terminated_ref
    assert int(obs) == 0  # auto-reset


@pytest.mark.parametrize("map_name", ["4x4", "8x8"])
def test_truncation_at_the_step_limit_matches_gymnasiums_time_limit(map_name):
    env, params = rljax.make("FrozenLake-v1", map_name=map_name, is_slippery=False)
    reference = gymnasium_env(map_name, False)
    reference.reset(seed=0)
    limit = params.max_steps_in_episode
    ref_truncated = []
    for _ in range(limit):
        _, _, terminated_ref, truncated_ref, _ = reference.step(LEFT)  # state 0 stays put
        assert not terminated_ref
        ref_truncated.append(truncated_ref)

    def one_step(state, key):
        obs, state, reward, terminated, truncated, _ = env.step(key, state, LEFT, params)
        return state, (obs, terminated, truncated, state.time)

    _, state = env.reset(jax.random.key(0), params)
    keys = jax.random.split(jax.random.key(1), limit + 1)
    _, (obs, terminated, truncated, time) = jax.jit(
        lambda s: jax.lax.scan(one_step, s, keys)
    )(state)
    np.testing.assert_array_equal(np.asarray(truncated[:limit]), ref_truncated)
    assert bool(truncated[limit - 1]) and not bool(np.any(truncated[: limit - 1]))
    assert not bool(np.any(terminated))
    assert int(time[limit - 1]) == 0 and int(time[limit]) == 1  # auto-reset after the cut
    assert not bool(truncated[limit])


def test_concrete_out_of_range_actions_raise_and_traced_ones_are_clipped():
    env, params = rljax.make("FrozenLake-v1", is_slippery=False)
    _, state = env.reset(jax.random.key(0), params)
    for bad in (4, -1, 1.5):
        with pytest.raises(ValueError, match="FrozenLake-v1"):
            env.step(jax.random.key(1), state, bad, params)
    state = state.replace(pos=jnp.asarray(4, jnp.int32))  # (1, 0): UP leads to 0, LEFT stays
    step = jax.jit(lambda action: env.step(jax.random.key(1), state, action, params)[0])
    assert int(step(jnp.int32(7))) == int(step(jnp.int32(UP))) == 0
    assert int(step(jnp.int32(-3))) == int(step(jnp.int32(LEFT))) == 4


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(map_name="5x5"), "map_name"),
        (dict(is_slippery="yes"), "is_slippery"),
        (dict(desc=["SFX", "FFG"]), "unknown tiles"),
        (dict(desc=["SF", "FFG"]), "equal length"),
        (dict(desc=["FF", "FG"]), "start tile"),
        (dict(success_rate=1.5), "success_rate"),
        (dict(max_steps_in_episode=0), "max_steps_in_episode"),
    ],
)
def test_bad_arguments_raise_value_error_naming_them(kwargs, match):
    with pytest.raises(ValueError, match=match):
        rljax.make("FrozenLake-v1", **kwargs)
