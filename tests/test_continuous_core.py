"""The continuous-control pieces in rljax.core that SAC and TD3 are built from: the tanh-squashed
Gaussian's density (against a numerical change of variables and a histogram), the rescaling to
the Box bounds, the stacked twin critics and the actors (against numpy forward passes), and the
colored exploration noise (its variance and its spectrum, from numpy's FFT)."""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rljax.core import off_policy
from rljax.core.networks import ContinuousActor, QCritic, apply_critics, init_critics
from rljax.core.policies import (
    LOG_STD_MAX, LOG_STD_MIN, GaussianParams, squashed_gaussian_mode, squashed_gaussian_sample, to_box,
)
from tiny import numpy_mlp

LOW, HIGH = np.array([-2.0, 0.0]), np.array([2.0, 3.0])


def box_action(u):
    """b = low + (tanh(u) + 1) (high - low) / 2 in float64 numpy: the env's action of u."""
    return LOW + (np.tanh(u) + 1.0) * (HIGH - LOW) / 2.0


@pytest.mark.parametrize("noise", [[0.3, -1.2], [2.5, 0.1], [-3.0, 4.0]])
def test_squashed_log_prob_is_the_gaussians_minus_a_finite_difference_log_jacobian(noise):
    """log p(b) = log N(u; mean, std) - log |det db/du| for b = to_box(tanh(u)), the Jacobian
    taken by central differences in float64, and log p(b) = log pi(a) - sum log((high-low)/2)."""
    mean, log_std = np.array([0.4, -0.8]), np.array([-0.5, 0.3])
    noise = np.asarray(noise)
    u = mean + np.exp(log_std) * noise
    gaussian = np.sum(-0.5 * noise ** 2 - log_std - 0.5 * math.log(2 * math.pi))
    h = 1e-6
    jacobian = np.stack([(box_action(u + h * e) - box_action(u - h * e)) / (2 * h) for e in np.eye(2)], 1)
    expected = gaussian - math.log(abs(np.linalg.det(jacobian)))

    action, log_prob = squashed_gaussian_sample(
        GaussianParams(jnp.asarray(mean, jnp.float32), jnp.asarray(log_std, jnp.float32)),
        jnp.asarray(noise, jnp.float32))
    np.testing.assert_allclose(np.asarray(action), np.tanh(u), rtol=1e-5, atol=1e-6)
    env_log_density = float(log_prob) - np.sum(np.log((HIGH - LOW) / 2))
    np.testing.assert_allclose(env_log_density, expected, rtol=2e-4, atol=2e-4)
    np.testing.assert_allclose(np.asarray(to_box(action, tuple(LOW), tuple(HIGH))), box_action(u),
                               rtol=1e-5, atol=1e-5)


def test_squashed_density_matches_a_histogram_of_its_samples():
    """One action, mean 0.5, std 0.8: exp(log pi) at bin centres against the fraction of 400k
    samples falling in each bin of width 0.05 over (-1, 1)."""
    dist = GaussianParams(jnp.full((1,), 0.5), jnp.full((1,), math.log(0.8)))
    noise = np.random.default_rng(0).standard_normal((400_000, 1)).astype(np.float32)
    actions, _ = squashed_gaussian_sample(dist, jnp.asarray(noise))
    counts, edges = np.histogram(np.asarray(actions)[:, 0], bins=40, range=(-1.0, 1.0))
    centres = (edges[:-1] + edges[1:]) / 2
    empirical = counts / (len(noise) * (edges[1] - edges[0]))
    # the noise that maps to each centre: u = atanh(a), noise = (u - mean) / std
    centre_noise = (np.arctanh(centres) - 0.5) / 0.8
    _, log_prob = squashed_gaussian_sample(
        GaussianParams(jnp.full((40, 1), 0.5), jnp.full((40, 1), math.log(0.8))),
        jnp.asarray(centre_noise[:, None], jnp.float32))
    inner = slice(2, -2)  # the outer bins' density changes too fast inside one bin
    np.testing.assert_allclose(empirical[inner], np.exp(np.asarray(log_prob))[inner], rtol=0.06)


def test_squashed_log_prob_stays_finite_where_tanh_rounds_to_one():
    _, log_prob = squashed_gaussian_sample(GaussianParams(jnp.array([30.0]), jnp.array([0.0])),
                                           jnp.array([0.0]))
    # log N(0) - log(1 - tanh(30)^2) = -log(2 pi)/2 - 2 (log 2 - 30 - softplus(-60))
    np.testing.assert_allclose(float(log_prob), -0.5 * math.log(2 * math.pi) - 2 * (math.log(2) - 30),
                               rtol=1e-6)
    assert float(squashed_gaussian_mode(GaussianParams(jnp.array([0.3]), jnp.array([1.0])))[0]) == \
        pytest.approx(math.tanh(0.3), rel=1e-6)


def test_to_box_maps_the_unit_cube_onto_the_bounds():
    corners = to_box(jnp.array([[-1.0, -1.0], [1.0, 1.0], [0.0, 0.0]]), tuple(LOW), tuple(HIGH))
    np.testing.assert_allclose(np.asarray(corners), [LOW, HIGH, (LOW + HIGH) / 2])


def test_stacked_critics_are_each_critic_applied_on_its_own():
    critic = QCritic((5, 4))
    obs, action = jnp.linspace(-1, 1, 6).reshape(2, 3), jnp.array([[0.2], [-0.7]])
    params = init_critics(critic, jax.random.key(0), obs[0], action[0])
    q = apply_critics(critic, params, obs, action)
    chex.assert_shape(q, (2, 2))
    for i in range(2):
        layers = jax.tree.map(lambda x: x[i], params)["params"]["MLP_0"]
        inputs = np.concatenate([np.asarray(obs), np.asarray(action)], axis=-1)
        np.testing.assert_allclose(np.asarray(q[i]), numpy_mlp(layers, inputs, lambda x: np.maximum(x, 0))[:, 0],
                                   rtol=1e-5, atol=1e-6)
    assert not np.allclose(np.asarray(q[0]), np.asarray(q[1]))  # independently initialised


def test_actors_give_a_clipped_gaussian_or_a_tanh_action():
    obs = jnp.array([[0.5, -0.5, 2.0]])
    stochastic = ContinuousActor(2, (4,), stochastic=True)
    params = stochastic.init(jax.random.key(1), obs)
    big = jax.tree.map(lambda x: 1e3 * x, params)  # drives the log-stds past the clip
    layers = params["params"]["MLP_0"]
    raw = numpy_mlp(layers, obs, lambda x: np.maximum(x, 0))
    dist = stochastic.apply(params, obs)
    np.testing.assert_allclose(np.asarray(dist.mean), raw[:, :2], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(dist.log_std), np.clip(raw[:, 2:], LOG_STD_MIN, LOG_STD_MAX),
                               rtol=1e-5, atol=1e-6)
    clipped = np.asarray(stochastic.apply(big, obs).log_std)
    assert set(np.round(clipped.ravel(), 4)) <= {LOG_STD_MIN, LOG_STD_MAX}
    deterministic = ContinuousActor(2, (4,), stochastic=False)
    params = deterministic.init(jax.random.key(1), obs)
    raw = numpy_mlp(params["params"]["MLP_0"], obs, lambda x: np.maximum(x, 0))
    np.testing.assert_allclose(np.asarray(deterministic.apply(params, obs)), np.tanh(raw), rtol=1e-5)


def periodogram_slope(sequences: np.ndarray) -> float:
    """The log-log slope of the mean periodogram of `sequences` [..., H] over its frequencies
    1/H .. 1/4 (numpy's FFT)."""
    horizon = sequences.shape[-1]
    power = np.mean(np.abs(np.fft.rfft(sequences, axis=-1)) ** 2, axis=tuple(range(sequences.ndim - 1)))
    freqs = np.fft.rfftfreq(horizon)
    band = (freqs > 0) & (freqs <= 0.25)
    return float(np.polyfit(np.log(freqs[band]), np.log(power[band]), 1)[0])


@pytest.mark.parametrize("beta", [0.0, 1.0, 2.0])
def test_colored_noise_has_a_one_over_f_to_the_beta_spectrum_and_white_and_pink_unit_variance(beta):
    noise = np.asarray(off_policy.colored_noise(jax.random.key(2), beta, (256,), 512))
    assert noise.shape == (256, 512)
    if beta <= 1:  # (red noise's zero-frequency term, left out of the normalisation, adds ~25%)
        np.testing.assert_allclose(noise.var(), 1.0, rtol=0.1)
    np.testing.assert_allclose(periodogram_slope(noise), -beta, atol=0.1)
