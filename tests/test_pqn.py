"""PQN: its Q(lambda) targets against values worked out by hand, the epsilon schedule, the CNN
torso on MinAtar observations, determinism and vmapped-member isolation (issue 36)."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rljax.algos import dqn, ppo, pqn
from rljax.core.networks import ActorCritic, QNetwork
from rljax.core.returns import q_lambda_returns
from tests.tiny import raw

TINY = pqn.Config(num_envs=4, num_steps=8, num_minibatches=2, update_epochs=2,
                  total_timesteps=4 * 8 * 3, hidden_sizes=(16,))

# Two envs, four steps: env 0 is cut by the time limit at t = 2, env 1 terminates at t = 1.
REWARDS = np.array([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0], [4.0, 4.0]], np.float32)
TERMINATED = np.array([[0, 0], [0, 1], [0, 0], [0, 0]], bool)
TRUNCATED = np.array([[0, 0], [0, 0], [1, 0], [0, 0]], bool)
NEXT_MAX_Q = np.array([[10.0, 10.0], [20.0, 20.0], [30.0, 30.0], [40.0, 40.0]], np.float32)
GAMMA = 0.5

# By hand, G_t = r_t + g (1 - term_t) (cut_t ? M_t : (1 - l) M_t + l G_{t+1}), g = 0.5:
# env 0: G3 = 4 + 20 = 24 (rollout end); G2 = 3 + 15 = 18 (truncated: bootstrap from M2 = 30);
#        G1 = 2 + 0.5 ((1 - l) 20 + l 18); G0 = 1 + 0.5 ((1 - l) 10 + l G1).
# env 1: G3 = 24; G2 = 3 + 0.5 ((1 - l) 30 + l 24); G1 = 2 (terminated); G0 = 1 + 0.5 ((1 - l) 10 + 2 l).
EXPECTED = {
    # lambda 0: one-step TD, r + g M (r at the termination)
    0.0: [[6.0, 6.0], [12.0, 2.0], [18.0, 18.0], [24.0, 24.0]],
    # lambda 1: the Monte-Carlo return to the cut, bootstrapped at the truncation and the end:
    # env 0: G0 = 1 + 0.5 2 + 0.25 3 + 0.125 30 = 6.5; env 1: G0 = 1 + 0.5 2 = 2, G2 = 3 + 0.5 24
    1.0: [[6.5, 2.0], [11.0, 2.0], [18.0, 15.0], [24.0, 24.0]],
    # lambda 0.5: G1 = 2 + 0.5 (10 + 9) = 11.5, G0 = 1 + 0.5 (5 + 5.75) = 6.375;
    # env 1: G2 = 3 + 0.5 (15 + 12) = 16.5, G0 = 1 + 0.5 (5 + 1) = 4
    0.5: [[6.375, 4.0], [11.5, 2.0], [18.0, 16.5], [24.0, 24.0]],
}


@pytest.mark.parametrize("lam", sorted(EXPECTED))
def test_q_lambda_targets_bootstrap_at_a_truncation_and_not_at_a_termination(lam):
    targets = q_lambda_returns(jnp.asarray(REWARDS), jnp.asarray(TERMINATED), jnp.asarray(TRUNCATED),
                               jnp.asarray(NEXT_MAX_Q), GAMMA, lam)
    chex.assert_trees_all_close(targets, jnp.asarray(EXPECTED[lam], jnp.float32), rtol=1e-6)


def test_epsilon_is_one_value_per_iteration_linear_over_the_decay_fraction_of_iterations():
    """10 iterations, decay over half of them: 0.8 - 0.6 min(i / 5, 1) = 0.8, 0.68, 0.56, 0.44,
    0.32, then 0.2 (purejaxql's linear_schedule at its update count)."""
    config = pqn.Config(num_envs=2, num_steps=4, num_minibatches=1, update_epochs=1,
                        total_timesteps=80, hidden_sizes=(4,), epsilon_start=0.8,
                        epsilon_end=0.2, epsilon_decay_fraction=0.5)
    assert config.num_iterations == 10
    _, metrics = jax.jit(pqn.train)(jax.random.key(0), config)
    np.testing.assert_allclose(metrics["epsilon"],
                               [0.8, 0.68, 0.56, 0.44, 0.32, 0.2, 0.2, 0.2, 0.2, 0.2], rtol=1e-5)


def test_a_run_is_deterministic_and_finite():
    train = jax.jit(pqn.train)
    first = train(jax.random.key(3), TINY)
    second = train(jax.random.key(3), TINY)
    chex.assert_trees_all_equal(raw(first), raw(second))
    chex.assert_tree_all_finite(first[1])
    assert not bool(first[1]["diverged"][-1])


def test_vmapped_seeds_differ_and_a_member_equals_its_solo_run():
    # purejaxrl#35: a PRNGKey(0) inside train made every vmapped seed the same run.
    keys = jax.random.split(jax.random.key(7), 2)
    states, metrics = jax.jit(jax.vmap(pqn.train, in_axes=(0, None)))(keys, TINY)
    solo = jax.jit(pqn.train)
    for i in range(2):
        member = jax.tree.map(lambda x: x[i], (states.params, metrics))
        state_i, metrics_i = solo(keys[i], TINY)
        chex.assert_trees_all_close(member, (state_i.params, metrics_i), rtol=1e-5, atol=1e-6)
    assert not np.allclose(metrics["q_loss"][0], metrics["q_loss"][1])


def test_a_divergent_member_of_a_learning_rate_sweep_leaves_its_neighbour_untouched():
    from rljax.core.config import stack
    import dataclasses

    sweep = jax.jit(jax.vmap(pqn.train, in_axes=(None, 0)))
    with_lr = lambda lr: dataclasses.replace(TINY, learning_rate=lr)  # noqa: E731
    key = jax.random.key(11)
    bad_states, bad = sweep(key, stack([with_lr(1e-4), with_lr(1e30)]))
    good_states, good = sweep(key, stack([with_lr(1e-4), with_lr(1e-3)]))
    assert bool(bad["diverged"][1, -1]) and not bool(bad["diverged"][0, -1])
    chex.assert_tree_all_finite(bad_states.params)
    first = lambda tree: jax.tree.map(lambda x: x[0], tree)  # noqa: E731
    chex.assert_trees_all_equal(first(raw((bad_states.params, bad))), first(raw((good_states.params, good))))


def test_the_cnn_torso_reads_a_minatar_observation():
    """Breakout-MinAtar: [10, 10, 4] -> 16 filters of 3x3, VALID -> [8, 8, 16] = 1024 features ->
    the hidden layers -> 3 actions; leading axes are free."""
    obs = jnp.zeros((5, 2, 10, 10, 4))
    network = QNetwork(num_actions=3, hidden_sizes=(128,), obs_ndim=3, layer_norm=True)
    # shapes only: jax.eval_shape traces the networks without compiling them
    params = jax.eval_shape(network.init, jax.random.key(0), obs[0, 0])
    shapes = jax.tree.map(jnp.shape, params["params"])
    assert shapes["ConvTorso_0"]["Conv_0"] == {"kernel": (3, 3, 4, 16), "bias": (16,)}
    assert shapes["ConvTorso_0"]["LayerNorm_0"] == {"scale": (16,), "bias": (16,)}
    assert shapes["MLP_0"]["Dense_0"]["kernel"] == (8 * 8 * 16, 128)
    assert shapes["MLP_0"]["Dense_1"]["kernel"] == (128, 3)
    chex.assert_shape(jax.eval_shape(network.apply, params, obs), (5, 2, 3))
    actor_critic = ActorCritic(num_actions=3, obs_ndim=3)
    params = jax.eval_shape(actor_critic.init, jax.random.key(0), obs[0, 0])
    assert set(params["params"]) == {"actor", "critic", "actor_conv", "critic_conv"}
    logits, value = jax.eval_shape(actor_critic.apply, params, obs)
    chex.assert_shape((logits, value), ((5, 2, 3), (5, 2)))


def test_the_convolution_is_a_3x3_valid_correlation_then_relu():
    """Without LayerNorm the torso's output at filter f, pixel (i, j) is
    relu(b_f + sum_{di, dj, c} x[i + di, j + dj, c] w[di, dj, c, f]), computed here in numpy."""
    from rljax.core.networks import ConvTorso

    x = jax.random.normal(jax.random.key(1), (10, 10, 4))
    torso = ConvTorso()
    params = torso.init(jax.random.key(0), x)
    kernel = np.asarray(params["params"]["Conv_0"]["kernel"], np.float64)
    bias = np.linspace(-0.5, 0.5, 16)  # flax starts biases at 0; these make the bias count
    params = {"params": {"Conv_0": {"kernel": params["params"]["Conv_0"]["kernel"],
                                    "bias": jnp.asarray(bias, jnp.float32)}}}
    xs = np.asarray(x, np.float64)
    expected = np.zeros((8, 8, 16))
    for i in range(8):
        for j in range(8):
            expected[i, j] = np.einsum("abc,abcf->f", xs[i:i + 3, j:j + 3], kernel) + bias
    expected = np.maximum(expected, 0).reshape(-1)
    np.testing.assert_allclose(torso.apply(params, x), expected, rtol=1e-4, atol=1e-5)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("module, fields", [
    (pqn, dict(num_envs=4, num_steps=8, num_minibatches=2, update_epochs=1, total_timesteps=64,
               hidden_sizes=(16,))),
    (dqn, dict(num_envs=2, buffer_size=64, batch_size=8, total_timesteps=48, learning_starts=8,
               train_frequency=2, target_update_interval=8, hidden_sizes=(16,))),
    (ppo, dict(num_envs=2, num_steps=8, total_timesteps=32, num_minibatches=2, update_epochs=1,
               actor_hidden=(16,), critic_hidden=(16,))),
], ids=["pqn", "dqn", "ppo"])
def test_a_few_iterations_on_breakout_minatar_go_through_the_cnn_with_finite_metrics(module, fields):
    config = module.Config(env_id="Breakout-MinAtar", **fields)
    state, metrics = jax.jit(module.train)(jax.random.key(0), config)
    chex.assert_tree_all_finite(metrics)
    assert not bool(metrics["diverged"][-1])
    paths = [jax.tree_util.keystr(path) for path, _ in jax.tree_util.tree_flatten_with_path(state.params)[0]]
    assert any("Conv_0" in path for path in paths), paths
