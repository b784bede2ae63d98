"""The rollout scan and the episode tracker across auto-resets."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rljax
from rljax.core import rollout as rollout_lib
from rljax.envs._common import draw_where
from rljax.core.rollout import init_runner, mean_completed, rollout, step_envs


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


@pytest.mark.parametrize("env_id, noise_first, where_done", [
    ("CartPole-v1", False, False), ("CartPole-v1", True, False), ("Acrobot-v1", True, False),
    ("Pendulum-v1", True, False), ("CartPole-v1", False, True), ("Acrobot-v1", True, True)])
def test_presampled_rollout_is_env_step_with_the_same_keys(env_id, noise_first, where_done,
                                                           monkeypatch):
    """Resets drawn before the scan (`draw_resets`), or only where an episode ended
    (`step_batch`, what many envs get: `where_done`), and policy noise drawn before it
    (`policy_noise`) change where random numbers are drawn, not which: the rollout equals
    env.step called one step at a time with the documented keys, auto-resets included."""
    env, params = rljax.make(env_id)
    batch_calls = []
    if where_done:  # 6 envs count as many; record that the rollout steps through step_batch
        monkeypatch.setattr(rollout_lib, "RESETS_WHERE_DONE_MIN_ENVS", 6)
        step_batch = type(env).step_batch
        monkeypatch.setattr(type(env), "step_batch",
                            lambda self, *a, **k: batch_calls.append(1) or step_batch(self, *a, **k))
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
    assert len(batch_calls) == where_done  # traced once, in the scan's body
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
    step_keys, resets = jax.jit(env.draw_resets)(keys, params)
    chex.assert_shape(resets[0], (3, 4, 4))
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, None, None)))
    step_with_reset = jax.jit(jax.vmap(env.step_with_reset, in_axes=(0, 0, None, None, 0)))
    for t in range(3):
        expected = step(keys[t], state, 1, params)
        got = step_with_reset(step_keys[t], state, 1, params, jax.tree.map(lambda x: x[t], resets))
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


# ---------------------------------------------------------------------------------------------
# Many envs: auto-reset states drawn only where an episode ended (env.step_batch, draw_where)
# ---------------------------------------------------------------------------------------------

def bits_of(key):
    return jax.random.bits(key, (3,))


@pytest.mark.parametrize("per_pass", [1, 3, 16])
@pytest.mark.parametrize("pattern", ["none", "some", "all"])
def test_draw_where_draws_exactly_the_selected_keys(per_pass, pattern):
    """Selected entries get vmap(draw)'s value for their key, the rest zeros, however many
    passes it takes (7 selected of 16 at 1 per pass: 7 passes; none selected: no pass)."""
    keys = jax.random.split(jax.random.key(0), 16)
    where = {"none": np.zeros(16, bool), "all": np.ones(16, bool),
             "some": np.isin(np.arange(16), [0, 2, 3, 7, 11, 14, 15])}[pattern]
    expected = np.where(where[:, None], np.asarray(jax.vmap(bits_of)(keys)), 0)
    for fn in (draw_where, jax.jit(draw_where, static_argnums=(0, 3))):
        got = fn(bits_of, keys, jnp.asarray(where), per_pass)
        np.testing.assert_array_equal(got, expected)


def test_draw_where_runs_only_the_passes_it_needs():
    """The loop's passes are ceil(selected / per_pass): a draw that counts its calls (a debug
    callback, called once per vmapped pass) sees 3 for 7 selected at 3 per pass, 6 for all
    16, and none when nothing is selected."""
    keys = jax.random.split(jax.random.key(1), 16)
    calls = []

    def counting(key):
        jax.debug.callback(lambda: calls.append(1))
        return bits_of(key)

    counted = jax.jit(draw_where, static_argnums=(0, 3))
    for selected, passes in ((7, 3), (0, 0), (16, 6)):
        calls.clear()
        jax.block_until_ready(counted(counting, keys, jnp.arange(16) < selected, 3))
        assert len(calls) == passes, (selected, len(calls))


BATCH_ENV_IDS = ["CartPole-v1", "Acrobot-v1", "Pendulum-v1", "MountainCar-v0", "FrozenLake-v1"]


def near_limit_batch(env_id, num_envs, seed=0):
    """`num_envs` reset envs, env i at i % 7 steps before its time limit (so that several
    truncate at every step and some run on), and a step function of random actions."""
    env, params = rljax.make(env_id)
    _, state = jax.vmap(env.reset, in_axes=(0, None))(
        jax.random.split(jax.random.key(seed), num_envs), params)
    state = state.replace(time=params.max_steps_in_episode - 1 - jnp.arange(num_envs) % 7)
    return env, params, state


@pytest.mark.parametrize("env_id", BATCH_ENV_IDS)
def test_step_batch_is_vmapped_step_with_the_same_keys(env_id):
    """Five steps of 24 envs, resets drawn 2 per pass (up to 4 passes per step): the same
    flags, rewards and states as `vmap(env.step)`, and every reset's state is `reset(key)`."""
    env, params, state = near_limit_batch(env_id, 24)
    vmapped = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    batched = jax.jit(lambda k, s, a: env.step_batch(k, s, a, params, resets_per_pass=2))
    expected_state = state
    resets_seen = 0
    for t in range(5):
        keys = jax.random.split(jax.random.key(100 + t), 24)
        action = draw_actions(jax.random.key(200 + t), env, 24)
        expected = vmapped(keys, expected_state, action, params)
        got = batched(keys, state, action)
        done = np.asarray(expected[3] | expected[4])
        resets_seen += int(done.sum())
        np.testing.assert_array_equal(got[3], expected[3])
        np.testing.assert_array_equal(got[4], expected[4])
        chex.assert_trees_all_close(got[:3], expected[:3], rtol=1e-6, atol=1e-7)
        reset_obs, _ = jax.vmap(env.reset, in_axes=(0, None))(
            jax.vmap(lambda k: env.split_step_key(k)[1])(keys), params)
        chex.assert_trees_all_close(got[0][done], reset_obs[done], rtol=0, atol=0)
        state, expected_state = got[1], expected[1]
    assert resets_seen > 10


def test_step_batch_of_vmapped_members_is_each_member_alone():
    """Under vmap (a sweep's seeds) the pass loop runs until every member has drawn its
    resets; each member's step is the one it takes alone."""
    env, params, state = near_limit_batch("CartPole-v1", 12)
    members = jax.tree.map(lambda x: jnp.stack([x, x, x]), state)
    # member 0 resets nothing, member 2 everything, member 1 what the time limit gives
    members = members.replace(time=members.time.at[0].set(0).at[2].set(params.max_steps_in_episode - 1))
    keys = jax.random.split(jax.random.key(7), (3, 12))
    action = jnp.ones((3, 12), jnp.int32)
    step = lambda k, s: env.step_batch(k, s, action[0], params, resets_per_pass=1)  # noqa: E731
    together = jax.jit(jax.vmap(step))(keys, members)
    for m in range(3):
        alone = jax.jit(step)(keys[m], jax.tree.map(lambda x: x[m], members))
        chex.assert_trees_all_close(jax.tree.map(lambda x: x[m], together), alone, rtol=0, atol=0)
    done = np.asarray(together[3] | together[4])
    assert done.sum(axis=1).tolist() == [0, 2, 12]  # member 1: envs 0 and 7 hit the limit


def test_step_batch_checks_a_concrete_batch_of_actions():
    """A concrete batch with one bad action is refused before anything is compiled."""
    env, params, state = near_limit_batch("CartPole-v1", 4)
    keys = jax.random.split(jax.random.key(0), 4)
    with pytest.raises(ValueError, match="allowed actions are 0..1"):
        env.step_batch(keys, state, np.array([0, 1, 2, 0]), params)
    env, params, state = near_limit_batch("Pendulum-v1", 2)
    with pytest.raises(ValueError, match="not a finite number"):
        env.step_batch(keys[:2], state, np.array([[0.5], [np.nan]]), params)


def test_many_envs_on_a_cpu_step_through_step_batch_and_few_or_elsewhere_do_not(monkeypatch):
    """The rule: rljax envs on a CPU backend, at least RESETS_WHERE_DONE_MIN_ENVS of them in a
    rollout (below it resets are drawn ahead), at least STEP_BATCH_MIN_ENVS a step at a time
    (`step_envs`: evaluation's and Q-learning's step, where nothing is drawn ahead)."""
    env, params = rljax.make("CartPole-v1")
    many, few = rollout_lib.RESETS_WHERE_DONE_MIN_ENVS, rollout_lib.STEP_BATCH_MIN_ENVS
    assert rollout_lib.draws_resets_where_done(env, many)
    assert not rollout_lib.draws_resets_where_done(env, many - 1)
    gymnax_env, _ = __import__("gymnax").make("CartPole-v1")
    assert not rollout_lib.draws_resets_where_done(gymnax_env, many)
    calls = []
    step_batch = type(env).step_batch
    monkeypatch.setattr(type(env), "step_batch",
                        lambda self, *a, **k: calls.append(1) or step_batch(self, *a, **k))

    # which path is taken is decided while tracing: jax.eval_shape traces without compiling
    def one_step(num_envs):
        def step():
            runner = init_runner(jax.random.key(0), env, params, num_envs)
            return step_envs(jax.random.key(1), runner, jnp.ones(num_envs, jnp.int32), env, params)[1]

        chex.assert_shape(jax.eval_shape(step).obs, (num_envs, 4))

    for num_envs, through_batch in ((many, True), (few, True), (few - 1, False)):
        calls.clear()
        one_step(num_envs)
        assert calls == [1] * through_batch, num_envs
    calls.clear()
    jax.eval_shape(lambda: rollout(jax.random.key(1), init_runner(jax.random.key(0), env, params, few),
                                   random_policy(2), None, env, params, 3))
    assert calls == []  # a rollout of few envs draws its resets ahead
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert not rollout_lib.draws_resets_where_done(env, many)
    one_step(many)
    assert calls == []


def test_ppo_with_many_envs_trains_through_step_batch_as_with_resets_drawn_ahead(monkeypatch):
    """PPO at 256 envs (the where-done path) and the same run with every reset drawn ahead:
    the same episodes end (the iteration's episode count, exact) and the same metrics (floats
    to the last bits fusion may change), for two vmapped seeds; the first traced through
    step_batch, the second not."""
    from rljax.algos import ppo

    config = ppo.Config(num_envs=256, num_steps=8, total_timesteps=256 * 8 * 2, num_minibatches=4,
                        update_epochs=1)
    keys = jax.random.split(jax.random.key(11), 2)
    calls = []
    env_class = type(rljax.make("CartPole-v1")[0])
    step_batch = env_class.step_batch
    monkeypatch.setattr(env_class, "step_batch",
                        lambda self, *a, **k: calls.append(1) or step_batch(self, *a, **k))
    where_done = jax.jit(jax.vmap(lambda key: ppo.train(key, config)[1]))(keys)
    assert calls, "PPO at 256 envs did not step through step_batch"
    calls.clear()
    monkeypatch.setattr(rollout_lib, "RESETS_WHERE_DONE_MIN_ENVS", 257)
    ahead = jax.jit(jax.vmap(lambda key: ppo.train(key, config)[1]))(keys)
    assert not calls
    chex.assert_trees_all_close(where_done, ahead, rtol=1e-5, atol=1e-6)
    assert float(np.asarray(where_done["episode_return"])[:, -1].min()) > 0  # episodes did end


def test_transition_gradients_flow_through_step_batch_as_through_vmapped_step():
    """With gymnax's transition gradients on, d(next theta_dot)/d(action) through step_batch
    is vmap(step)'s: 3 / (m l^2) * dt = 0.15 for an env that steps on, 0 for one that resets
    (the reset's state does not depend on the action); the reset loop carries no tangent."""
    env, params = rljax.make("Pendulum-v1")
    _, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.key(0), 4), params)
    state = state.replace(time=jnp.array([0, 0, 199, 199]))  # the last two truncate and reset
    differentiable = env.with_transition_gradients()
    keys = jax.random.split(jax.random.key(1), 4)

    def next_theta_dot(step, action):
        return step(keys, state, action[:, None], params)[1].theta_dot.sum()

    action = jnp.full((4,), 0.1)
    through_batch = jax.grad(lambda a: next_theta_dot(differentiable.step_batch, a))(action)
    through_vmap = jax.grad(lambda a: next_theta_dot(
        jax.vmap(differentiable.step, in_axes=(0, 0, 0, None)), a))(action)
    np.testing.assert_allclose(through_batch, [0.15, 0.15, 0.0, 0.0], rtol=1e-5)
    chex.assert_trees_all_close(through_batch, through_vmap, rtol=0, atol=0)
