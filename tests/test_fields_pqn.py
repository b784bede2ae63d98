"""PQN's Config fields, each against a number worked out here (issue 36): the run's and the
rollout's sizes, the minibatch steps, the Q-network's layers, LayerNorm and BatchNorm, the optimizer's
step size, clip and decay, the targets' gamma, lambda and reward scale, and epsilon in acting."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rljax.algos import pqn


def small(**fields) -> pqn.Config:
    base = dict(num_envs=3, num_steps=5, num_minibatches=1, update_epochs=1, total_timesteps=15,
                hidden_sizes=(4,))
    return pqn.Config(**{**base, **fields})


def test_env_id_num_envs_num_steps_and_total_timesteps_size_the_rollout_and_the_run():
    """37 steps at 3 x 5 an iteration is 2 iterations of 15; Acrobot: 6 observations, 3 actions."""
    config = small(env_id="Acrobot-v1", total_timesteps=37)
    assert config.num_iterations == 2
    state, metrics = jax.jit(pqn.train)(jax.random.key(0), config)
    np.testing.assert_array_equal(metrics["env_steps"], [15, 30])
    assert state.runner.obs.shape == (3, 6)
    assert state.params["params"]["MLP_0"]["Dense_1"]["kernel"].shape == (4, 3)
    parts = pqn.make_parts(config)
    _, transitions, _, targets = pqn.collect(jax.random.key(1), state.params, state.runner,
                                             0.5, config, parts)
    assert transitions.obs.shape == (5, 3, 6) and targets.shape == (5, 3)


def test_an_iteration_takes_update_epochs_times_num_minibatches_radam_steps():
    config = small(update_epochs=3, num_minibatches=5)
    state = pqn.init(jax.random.key(0), config)
    state, _ = jax.jit(pqn.run, static_argnums=2)(state, config, 1)
    counts = [int(x) for x in jax.tree.leaves(state.opt_state) if jnp.issubdtype(x.dtype, jnp.integer)]
    assert counts and set(counts) == {15}, counts


def test_hidden_sizes_give_the_q_networks_layer_sizes():
    """CartPole: 4 observations, 2 actions."""
    params = pqn.init(jax.random.key(0), small(hidden_sizes=(3, 5))).params["params"]["MLP_0"]
    assert {name: layer["kernel"].shape for name, layer in params.items() if "Dense" in name} == {
        "Dense_0": (4, 3), "Dense_1": (3, 5), "Dense_2": (5, 2)}


def test_layer_norm_normalises_every_hidden_layer_before_the_relu():
    """Q = W2 relu(LN(W1 x + b1)) + b2 with LN(h) = (h - mean h) / sqrt(var h + 1e-6) s + c over
    the layer's units, in numpy (LN's scale and bias set away from 1 and 0); without
    `layer_norm` there is no LN layer and Q = W2 relu(W1 x + b1) + b2."""
    x = np.array([[0.3, -1.2, 0.5, 2.0], [1.0, 0.1, -0.4, 0.2]], np.float32)
    for layer_norm in (True, False):
        config = small(hidden_sizes=(6,), layer_norm=layer_norm)
        network = pqn.make_parts(config).network
        params = pqn.init(jax.random.key(0), config).params
        layers = jax.tree.map(np.asarray, params["params"]["MLP_0"])
        assert ("LayerNorm_0" in layers) == layer_norm
        h = x.astype(np.float64) @ layers["Dense_0"]["kernel"] + layers["Dense_0"]["bias"]
        if layer_norm:
            scale, bias = np.linspace(0.5, 2.0, 6), np.linspace(-0.3, 0.3, 6)
            layers["LayerNorm_0"] = {"scale": scale, "bias": bias}
            params = {"params": {"MLP_0": jax.tree.map(jnp.float32, layers)}}
            h = (h - h.mean(-1, keepdims=True)) / np.sqrt(h.var(-1, keepdims=True) + 1e-6) * scale + bias
        expected = np.maximum(h, 0) @ layers["Dense_1"]["kernel"] + layers["Dense_1"]["bias"]
        np.testing.assert_allclose(network.apply(params, x), expected, rtol=1e-4, atol=1e-5)


def _batch_norm_q(x, layers, stats, use):
    """numpy Q = W2 relu(BN(W1 x + b1)) + b2, BN by the batch's statistics (`use` "batch": its
    mean and biased variance) or by the running ones, epsilon 1e-5; and the hidden h."""
    h = x.astype(np.float64) @ layers["Dense_0"]["kernel"] + layers["Dense_0"]["bias"]
    mean, var = (h.mean(0), h.var(0)) if use == "batch" else (stats["mean"], stats["var"])
    normed = (h - mean) / np.sqrt(var + 1e-5) * layers["BatchNorm_0"]["scale"] + layers["BatchNorm_0"]["bias"]
    return np.maximum(normed, 0) @ layers["Dense_1"]["kernel"] + layers["Dense_1"]["bias"], h


def test_batch_norm_uses_the_minibatchs_statistics_in_a_step_and_the_running_ones_when_acting():
    """With batch_norm: acting normalises by the running mean and variance; a gradient step's
    loss is 0.5 mean (Q(s, a) - G)^2 with Q normalised by the minibatch's own statistics, and
    the step leaves the running averages at 0.99 old + 0.01 the minibatch's (RAdam does not move
    them); layer_norm and batch_norm together are refused."""
    x = np.array([[0.3, -1.2, 0.5, 2.0], [1.0, 0.1, -0.4, 0.2], [-0.7, 0.4, 0.9, -1.1]], np.float32)
    config = small(hidden_sizes=(6,), layer_norm=False, batch_norm=True, num_envs=3, num_steps=1,
                   total_timesteps=3)
    parts = pqn.make_parts(config)
    variables = jax.tree.map(np.asarray, pqn.init(jax.random.key(0), config).params)
    layers = variables["params"]["MLP_0"]
    assert "LayerNorm_0" not in layers
    layers["BatchNorm_0"] = {"scale": np.linspace(0.5, 2.0, 6), "bias": np.linspace(-0.3, 0.3, 6)}
    stats = {"mean": np.linspace(-0.2, 0.3, 6), "var": np.linspace(0.5, 1.5, 6)}
    variables = jax.tree.map(jnp.float32, {"params": {"MLP_0": layers},
                                           "batch_stats": {"MLP_0": {"BatchNorm_0": stats}}})
    expected, _ = _batch_norm_q(x, layers, stats, "running")
    np.testing.assert_allclose(parts.network.apply(variables, x), expected, rtol=1e-4, atol=1e-5)
    state = pqn.init(jax.random.key(0), config).replace(params=variables)
    np.testing.assert_array_equal(pqn.act(config, state, x, jax.random.key(1)), expected.argmax(-1))

    action, target = np.array([0, 1, 1]), np.array([0.5, -0.2, 1.0])
    learner = pqn.Learner(variables, parts.optimizer.init(variables), jnp.ones((), bool))
    batch = pqn.Batch(jnp.asarray(x), jnp.asarray(action, jnp.int32), jnp.asarray(target, jnp.float32))
    learner, loss, _ = jax.jit(pqn.update, static_argnums=(3, 4))(jax.random.key(2), learner, batch,
                                                                    config, parts)
    q_train, h = _batch_norm_q(x, layers, stats, "batch")
    np.testing.assert_allclose(loss, 0.5 * np.mean((q_train[np.arange(3), action] - target) ** 2),
                               rtol=1e-4)
    new_stats = jax.tree.map(np.asarray, learner.params["batch_stats"]["MLP_0"]["BatchNorm_0"])
    np.testing.assert_allclose(new_stats["mean"], 0.99 * stats["mean"] + 0.01 * h.mean(0), rtol=1e-5)
    np.testing.assert_allclose(new_stats["var"], 0.99 * stats["var"] + 0.01 * h.var(0), rtol=1e-5)
    assert not np.allclose(learner.params["params"]["MLP_0"]["Dense_0"]["kernel"], layers["Dense_0"]["kernel"])

    with pytest.raises(ValueError, match="layer_norm and batch_norm are exclusive"):
        small(batch_norm=True)


def test_a_batch_norm_run_trains_with_finite_metrics_and_moving_running_averages():
    config = small(layer_norm=False, batch_norm=True, total_timesteps=45)
    state, metrics = jax.jit(pqn.train)(jax.random.key(0), config)
    chex.assert_tree_all_finite((state.params, metrics))
    assert not bool(state.diverged)
    stats = state.params["batch_stats"]["MLP_0"]["BatchNorm_0"]
    assert not np.allclose(stats["mean"], 0.0) and not np.allclose(stats["var"], 1.0)
    returns = pqn.evaluate(jax.random.key(1), config, state, 2)
    chex.assert_tree_all_finite(returns)


def test_the_optimizer_steps_by_learning_rate_decayed_over_the_run_with_anneal_lr():
    """RAdam's first steps are its bias-corrected momentum (rho_t < 5), which a constant gradient
    g keeps at g: step k (0-based) moves params by -lr (1 - k / K) g with anneal_lr, K = 2 x 2
    gradient steps in the run, and by -lr g without."""
    g = {"w": jnp.array([0.3, -0.4])}  # norm 0.5, under the clip
    for anneal, factors in ((True, [1.0, 0.75, 0.5]), (False, [1.0, 1.0, 1.0])):
        config = small(learning_rate=0.01, anneal_lr=anneal, num_envs=2, num_steps=2,
                       num_minibatches=2, total_timesteps=8)
        assert config.num_gradient_steps == 4
        optimizer = pqn.make_parts(config).optimizer
        opt_state = optimizer.init({"w": jnp.zeros(2)})
        for factor in factors:
            updates, opt_state = optimizer.update(g, opt_state)
            np.testing.assert_allclose(updates["w"], -0.01 * factor * np.array([0.3, -0.4]), rtol=1e-5)


def test_max_grad_norm_clips_the_gradient_before_the_step():
    """A gradient of norm 0.5 clipped to 0.1 is g / 5: the first step is -lr g / 5."""
    config = small(learning_rate=0.01, max_grad_norm=0.1)
    optimizer = pqn.make_parts(config).optimizer
    updates, _ = optimizer.update({"w": jnp.array([0.3, -0.4])}, optimizer.init({"w": jnp.zeros(2)}))
    np.testing.assert_allclose(updates["w"], -0.01 * np.array([0.06, -0.08]), rtol=1e-5)


def test_the_learning_rate_metric_is_the_rate_at_the_iterations_first_gradient_step():
    """3 iterations of 1 x 1 steps: lr (1 - i / 3) with anneal_lr, lr without."""
    for anneal, expected in ((True, [0.01, 0.01 * 2 / 3, 0.01 / 3]), (False, [0.01] * 3)):
        config = small(learning_rate=0.01, anneal_lr=anneal, total_timesteps=45)
        _, metrics = jax.jit(pqn.train)(jax.random.key(0), config)
        np.testing.assert_allclose(metrics["learning_rate"], expected, rtol=1e-5)


def numpy_targets(rewards, terminated, truncated, next_max_q, gamma, lam):
    """Q(lambda) targets by a plain loop: G_t = r_t + gamma (1 - term_t) (cut_t ? M_t :
    (1 - lam) M_t + lam G_{t+1}), cut_t = term_t or trunc_t or t = T-1."""
    steps = rewards.shape[0]
    targets = np.zeros_like(rewards, np.float64)
    for t in reversed(range(steps)):
        cut = terminated[t] | truncated[t] | (t == steps - 1)
        following = next_max_q[t] if t == steps - 1 else np.where(
            cut, next_max_q[t], (1 - lam) * next_max_q[t] + lam * targets[t + 1])
        targets[t] = rewards[t] + gamma * np.where(terminated[t], 0.0, following)
    return targets


def test_collect_uses_the_configs_gamma_q_lambda_and_reward_scale():
    """40 CartPole steps of 3 envs (episodes end inside them): the targets equal the loop above
    on the rewards times reward_scale, at three (gamma, lambda, scale) points."""
    for gamma, lam, scale in ((0.99, 0.95, 0.1), (0.5, 0.0, 1.0), (0.9, 1.0, 2.0)):
        config = small(num_steps=40, total_timesteps=120, gamma=gamma, q_lambda=lam, reward_scale=scale)
        parts = pqn.make_parts(config)
        state = pqn.init(jax.random.key(0), config)
        _, tr, _, targets = jax.jit(pqn.collect, static_argnums=(4, 5))(
            jax.random.key(1), state.params, state.runner, 1.0, config, parts)
        assert np.asarray(tr.terminated).any()
        next_max_q = np.asarray(parts.network.apply(state.params, tr.next_obs)).max(-1)
        expected = numpy_targets(np.asarray(tr.reward) * scale, np.asarray(tr.terminated),
                                 np.asarray(tr.truncated), next_max_q, gamma, lam)
        np.testing.assert_allclose(targets, expected, rtol=1e-5, atol=1e-5)


def test_epsilon_zero_acts_greedily_and_epsilon_one_uniformly():
    """With epsilon_start = epsilon_end = 0 every action of the first rollout is the argmax of
    the initial Q-network at its observation; at 1 about half of them are not (2 actions)."""
    @jax.jit  # the epsilons are leaves of the config: one program for both
    def actions_and_greedy(config):
        parts = pqn.make_parts(config)
        state = pqn.init(jax.random.key(0), config)
        _, tr, _, _ = pqn.collect(jax.random.key(1), state.params, state.runner,
                                  pqn.epsilon_at(config, 0), config, parts)
        return tr.action, jnp.argmax(parts.network.apply(state.params, tr.obs), axis=-1)

    def first_rollout(epsilon):
        config = small(num_envs=4, num_steps=16, total_timesteps=64, epsilon_start=epsilon,
                       epsilon_end=epsilon)
        return tuple(np.asarray(x) for x in actions_and_greedy(config))

    actions, greedy = first_rollout(0.0)
    np.testing.assert_array_equal(actions, greedy)
    actions, greedy = first_rollout(1.0)
    assert 16 <= np.sum(actions != greedy) <= 48  # Binomial(64, 1/2): 32 +- 4 sd
