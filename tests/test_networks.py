"""rljax.core.networks.linear: a dense layer computed for speed must be a dense layer, values and
gradients, for every shape the algorithms give it."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rljax.core import networks


def reference(x, kernel, bias):
    return jnp.einsum("...i,io->...o", x, kernel, precision="highest") + bias


@pytest.mark.parametrize("out", [1, 3, 5, 64])  # narrow (<= 4) and wide paths
@pytest.mark.parametrize("leading", [(), (5, 3)])
def test_linear_is_a_dense_layer_in_value_and_gradient(out, leading):
    kx, kk, kb, kg = jax.random.split(jax.random.key(out), 4)
    x = jax.random.normal(kx, leading + (6,))
    kernel = jax.random.normal(kk, (6, out))
    bias = jax.random.normal(kb, (out,))
    cotangent = jax.random.normal(kg, leading + (out,))
    chex.assert_trees_all_close(networks.linear(x, kernel, bias), reference(x, kernel, bias),
                                rtol=1e-5, atol=1e-5)
    loss = lambda f: lambda *args: jnp.sum(f(*args) * cotangent)  # noqa: E731
    ours = jax.grad(loss(networks.linear), argnums=(0, 1, 2))(x, kernel, bias)
    # the gradients by hand: dx = g W^T, dW = x^T g (summed over leading axes), db = sum g
    rows, grad_rows = x.reshape(-1, 6), cotangent.reshape(-1, out)
    by_hand = (cotangent @ kernel.T, rows.T @ grad_rows, grad_rows.sum(0))
    chex.assert_trees_all_close(ours, by_hand, rtol=1e-5, atol=1e-5)
    chex.assert_trees_all_close(ours, jax.grad(loss(reference), argnums=(0, 1, 2))(x, kernel, bias),
                                rtol=1e-5, atol=1e-5)


def test_linear_gradients_under_vmap_and_jit():
    """Per-member gradients of a vmapped, jitted layer (how a seed sweep uses it)."""
    x = jax.random.normal(jax.random.key(0), (3, 10, 8))
    kernels = jax.random.normal(jax.random.key(1), (3, 8, 16))
    biases = jnp.zeros((3, 16))
    grad = jax.jit(jax.vmap(jax.grad(lambda x, k, b: jnp.sum(jnp.tanh(networks.linear(x, k, b))),
                                     argnums=1)))
    expected = jax.vmap(jax.grad(lambda x, k, b: jnp.sum(jnp.tanh(reference(x, k, b))), argnums=1))
    chex.assert_trees_all_close(grad(x, kernels, biases), expected(x, kernels, biases),
                                rtol=1e-5, atol=1e-5)


def test_the_mlp_keeps_flax_dense_parameter_names_and_shapes():
    params = networks.MLP((5, 7), 2).init(jax.random.key(0), jnp.zeros((3,)))
    shapes = jax.tree.map(jnp.shape, params)
    assert shapes == {"params": {"Dense_0": {"kernel": (3, 5), "bias": (5,)},
                                 "Dense_1": {"kernel": (5, 7), "bias": (7,)},
                                 "Dense_2": {"kernel": (7, 2), "bias": (2,)}}}
    out = networks.MLP((5, 7), 2).apply(params, jnp.ones((4, 3)))
    p = params["params"]
    h = jnp.tanh(jnp.tanh(jnp.ones((4, 3)) @ p["Dense_0"]["kernel"] + p["Dense_0"]["bias"])
                 @ p["Dense_1"]["kernel"] + p["Dense_1"]["bias"])
    np.testing.assert_allclose(out, h @ p["Dense_2"]["kernel"] + p["Dense_2"]["bias"], rtol=1e-5, atol=1e-6)
