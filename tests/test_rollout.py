"""The rollout scan and the episode tracker across auto-resets."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rljax
from rljax.rollout import init_runner, mean_completed, rollout


def random_policy(num_actions):
    def policy(params, obs, key):
        action = jax.random.randint(key, obs.shape[:1], 0, num_actions)
        return action, {"log_prob": jnp.full(obs.shape[:1], -jnp.log(num_actions))}

    return policy


def run(env_id, num_envs=8, num_steps=300, seed=0):
    env, params = rljax.make(env_id)
    runner = init_runner(jax.random.key(seed), env, params, num_envs)
    fn = jax.jit(
        lambda key, runner: rollout(key, runner, random_policy(env.num_actions), None, env, params, num_steps)
    )
    return env, runner, fn(jax.random.key(seed + 1), runner)


def test_transition_shapes_are_steps_by_envs():
    env, _, (runner, transitions, completed) = run("Acrobot-v1", num_envs=5, num_steps=7)
    chex.assert_shape([transitions.obs, transitions.next_obs], (7, 5, 6))
    chex.assert_shape(
        [transitions.action, transitions.reward, transitions.terminated, transitions.truncated],
        (7, 5),
    )
    chex.assert_shape(transitions.extras["log_prob"], (7, 5))
    chex.assert_shape([completed.done, completed.returns, completed.lengths], (7, 5))
    chex.assert_shape(runner.obs, (5, 6))


def test_next_obs_is_the_following_obs_except_at_resets():
    _, _, (_, transitions, completed) = run("CartPole-v1")
    following = np.asarray(transitions.obs[1:])
    next_obs = np.asarray(transitions.next_obs[:-1])
    continuing = ~np.asarray(completed.done[:-1])
    np.testing.assert_array_equal(next_obs[continuing], following[continuing])
    assert not np.allclose(next_obs[~continuing], following[~continuing])


def test_episode_tracker_matches_rewards_summed_between_resets():
    _, _, (_, transitions, completed) = run("CartPole-v1", num_envs=6, num_steps=400)
    rewards = np.asarray(transitions.reward)
    done = np.asarray(completed.done)
    assert done.sum() > 20
    for env_index in range(rewards.shape[1]):
        running = 0.0
        length = 0
        for t in range(rewards.shape[0]):
            running += rewards[t, env_index]
            length += 1
            if done[t, env_index]:
                assert completed.returns[t, env_index] == running
                assert completed.lengths[t, env_index] == length
                running, length = 0.0, 0


def test_tracker_carries_partial_episodes_over_between_rollout_calls():
    env, params = rljax.make("CartPole-v1")
    policy = random_policy(2)
    runner = init_runner(jax.random.key(0), env, params, 4)
    step = jax.jit(lambda key, runner: rollout(key, runner, policy, None, env, params, 30))
    runner_a, _, _ = step(jax.random.key(2), runner)
    _, transitions_b, second = step(jax.random.key(3), runner_a)
    done_b = np.asarray(second.done)
    rewards_b = np.asarray(transitions_b.reward)
    checked = 0
    for e in range(4):
        if done_b[:, e].any():
            t = int(np.argmax(done_b[:, e]))  # first episode end in the second call
            expected = float(runner_a.episodes.running_return[e]) + rewards_b[: t + 1, e].sum()
            assert float(second.returns[t, e]) == expected
            assert int(second.lengths[t, e]) == int(runner_a.episodes.running_length[e]) + t + 1
            checked += 1
    assert checked >= 2


def test_mean_completed_keeps_previous_value_when_no_episode_ended():
    _, _, (_, _, completed) = run("CartPole-v1", num_envs=4, num_steps=300)
    mean_return, mean_length = mean_completed(completed, jnp.float32(-1.0), jnp.float32(-1.0))
    done = np.asarray(completed.done)
    np.testing.assert_allclose(mean_return, np.asarray(completed.returns)[done].mean(), rtol=1e-6)
    none = completed._replace(done=jnp.zeros_like(completed.done))
    mean_return, mean_length = mean_completed(none, jnp.float32(7.0), jnp.float32(3.0))
    assert float(mean_return) == 7.0 and float(mean_length) == 3.0


# ---------------------------------------------------------------------------------------------
# Randomness drawn before the scan: the same trajectory as stepping env.step with the same keys
# ---------------------------------------------------------------------------------------------


def draw_actions(key, env, num_envs):
    """A uniformly random action per env from `key`: int32[N], or float[N, 1] for a Box."""
    if env.name == "Pendulum-v1":
        return jax.random.uniform(key, (num_envs, 1), minval=-2.0, maxval=2.0)
    return jax.random.randint(key, (num_envs,), 0, env.num_actions)


def reference_rollout(key, runner, env, params, num_steps):
    """A Python loop of `env.step` (jitted per step) with keys derived as `rollout` documents:
    split(key, T) -> per step split -> (policy key, env key) -> split(env key, N)."""
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    obs, state = runner.obs, runner.env_state
    out = []
    for step_key in jax.random.split(key, num_steps):
        policy_key, env_key = jax.random.split(step_key)
        action = draw_actions(policy_key, env, obs.shape[0])
        keys = jax.random.split(env_key, obs.shape[0])
        next_obs, state, reward, terminated, truncated, info = step(keys, state, action, params)
        out.append((obs, action, reward, terminated, truncated, info["final_observation"]))
        obs = next_obs
    return [np.stack(x) for x in zip(*out)], obs


@pytest.mark.parametrize("env_id, noise_first", [
    ("CartPole-v1", False), ("CartPole-v1", True), ("Acrobot-v1", True), ("Pendulum-v1", True)])
def test_presampled_rollout_is_env_step_with_the_same_keys(env_id, noise_first):
    """Resets drawn before the scan (`draw_resets`) and policy noise drawn before it
    (`policy_noise`) change where random numbers are drawn, not which: the rollout equals
    env.step called one step at a time with the documented keys, auto-resets included."""
    env, params = rljax.make(env_id)
    num_envs = 6
    num_steps = 40  # short: whole trajectories part by chaos in float32 (DESIGN.md)
    runner = init_runner(jax.random.key(3), env, params, num_envs)
    # envs 5 to 10 steps before their time limit, so that truncations and resets happen
    near_limit = params.max_steps_in_episode - 5 - jnp.arange(num_envs)
    runner = runner._replace(env_state=runner.env_state.replace(time=near_limit))
    if noise_first:  # the actions themselves are the pre-drawn "noise"
        policy = lambda p, obs, noise: (noise, {})  # noqa: E731
        noise = lambda k: draw_actions(k, env, num_envs)  # noqa: E731
    else:
        policy = lambda p, obs, k: (draw_actions(k, env, num_envs), {})  # noqa: E731
        noise = None
    key = jax.random.key(5)
    final, transitions, _ = jax.jit(
        lambda key, runner: rollout(key, runner, policy, None, env, params, num_steps,
                                    policy_noise=noise)
    )(key, runner)
    (obs, action, reward, terminated, truncated, next_obs), final_obs = reference_rollout(
        key, runner, env, params, num_steps)
    assert int(np.asarray(terminated | truncated).sum()) > 0, "no auto-reset exercised"
    np.testing.assert_array_equal(transitions.terminated, terminated)
    np.testing.assert_array_equal(transitions.truncated, truncated)
    chex.assert_trees_all_close(
        (transitions.obs, transitions.action, transitions.reward, transitions.next_obs, final.obs),
        (obs, action, reward, next_obs, final_obs), rtol=1e-5, atol=1e-5,
    )  # float32 physics fused into another program differs in the last bits, growing slowly


def test_draw_resets_then_step_with_reset_is_step():
    """`step(key)` = `step_with_reset(step key, ..., reset drawn from key)`, for a key array."""
    env, params = rljax.make("CartPole-v1")
    keys = jax.random.split(jax.random.key(0), (3, 4))
    _, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.key(1), 4), params)
    state = state.replace(time=jnp.full((4,), 499))  # every env truncates: the reset is used
    step_keys, resets = env.draw_resets(keys, params)
    chex.assert_shape(resets[0], (3, 4, 4))
    for t in range(3):
        expected = jax.vmap(env.step, in_axes=(0, 0, None, None))(keys[t], state, 1, params)
        got = jax.vmap(env.step_with_reset, in_axes=(0, 0, None, None, 0))(
            step_keys[t], state, 1, params, jax.tree.map(lambda x: x[t], resets))
        chex.assert_trees_all_close(got, expected, rtol=0, atol=0)
        assert bool(jnp.all(expected[4]))  # truncated everywhere


class ForwardingWrapper:
    """A wrapper in gymnax's style: attributes it lacks are looked up on the inner env."""

    def __init__(self, env):
        self._env = env

    def __getattr__(self, name):
        return getattr(self._env, name)

    def step(self, key, state, action, params=None):
        obs, state, reward, terminated, truncated, info = self._env.step(key, state, action, params)
        return obs, state, reward * 0.0 + 7.0, terminated, truncated, info


def test_a_forwarding_wrapper_keeps_its_own_step():
    """The pre-drawn path is taken for envs whose class has `draw_resets`; a wrapper that
    forwards attributes to an rljax env must still be stepped through its own `step`."""
    env, params = rljax.make("CartPole-v1")
    wrapped = ForwardingWrapper(env)
    runner = init_runner(jax.random.key(0), wrapped, params, 3)
    _, transitions, _ = rollout(jax.random.key(1), runner, random_policy(2), None, wrapped, params, 5)
    np.testing.assert_array_equal(transitions.reward, np.full((5, 3), 7.0))
