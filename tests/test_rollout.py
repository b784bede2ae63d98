"""The rollout scan and the episode tracker across auto-resets."""

import chex
import jax
import jax.numpy as jnp
import numpy as np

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
