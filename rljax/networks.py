"""Flax MLPs for policies, values, actor-critics and Q-functions, and categorical helpers.

Every network maps observations [..., obs_dim] to outputs [..., k]; leading axes are free.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "tanh": nn.tanh,
    "relu": nn.relu,
}


def activation_fn(name: str) -> Callable[[jax.Array], jax.Array]:
    """The activation called `name`; ValueError lists the allowed names."""
    if name not in ACTIVATIONS:
        raise ValueError(f"activation {name!r} is unknown: allowed are {', '.join(ACTIVATIONS)}")
    return ACTIVATIONS[name]


class MLP(nn.Module):
    """Dense layers with `activation` between them, then a linear head of `out_dim`.

    With `orthogonal=True` (the PPO convention) hidden kernels are orthogonal with gain
    sqrt(2) and the head's with `head_scale`; biases are zero. Otherwise flax's defaults.
    Parameters are float32, or float64 under `jax_enable_x64` (flax's default would keep them
    float32 there, and optax then mixes float64 hyperparameters with float32 gradients).
    Returns float[..., out_dim].
    """

    hidden_sizes: Sequence[int]
    out_dim: int
    activation: str = "tanh"
    orthogonal: bool = True
    head_scale: float = 1.0

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        act = activation_fn(self.activation)
        for size in self.hidden_sizes:
            x = act(self._dense(size, math.sqrt(2.0))(x))
        return self._dense(self.out_dim, self.head_scale)(x)

    def _dense(self, features: int, scale: float) -> nn.Dense:
        param_dtype = jnp.result_type(float)
        if self.orthogonal:
            return nn.Dense(
                features,
                kernel_init=nn.initializers.orthogonal(scale),
                bias_init=nn.initializers.zeros,
                param_dtype=param_dtype,
            )
        return nn.Dense(features, param_dtype=param_dtype)


class ActorCritic(nn.Module):
    """Separate actor and critic torsos: obs [..., d] -> (logits [..., A], value [...])."""

    num_actions: int
    actor_hidden: Sequence[int] = (64, 64)
    critic_hidden: Sequence[int] = (64, 64)
    activation: str = "tanh"

    def setup(self) -> None:
        self.actor = MLP(self.actor_hidden, self.num_actions, self.activation, head_scale=0.01)
        self.critic = MLP(self.critic_hidden, 1, self.activation, head_scale=1.0)

    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        return self.actor(obs), self.critic(obs)[..., 0]

    def value(self, obs: jax.Array) -> jax.Array:
        """V(obs), float[...]."""
        return self.critic(obs)[..., 0]

    def logits(self, obs: jax.Array) -> jax.Array:
        """Policy logits, float[..., A]."""
        return self.actor(obs)


class PolicyNetwork(nn.Module):
    """A categorical policy: obs [..., d] -> logits [..., A]."""

    num_actions: int
    hidden_sizes: Sequence[int] = (64, 64)
    activation: str = "tanh"

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return MLP(self.hidden_sizes, self.num_actions, self.activation, head_scale=0.01)(obs)


class ValueNetwork(nn.Module):
    """A state-value function: obs [..., d] -> V [...]."""

    hidden_sizes: Sequence[int] = (64, 64)
    activation: str = "tanh"

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return MLP(self.hidden_sizes, 1, self.activation, head_scale=1.0)(obs)[..., 0]


class QNetwork(nn.Module):
    """Action values: obs [..., d] -> Q [..., A] (DQN: 120-84 ReLU, flax default init)."""

    num_actions: int
    hidden_sizes: Sequence[int] = (120, 84)
    activation: str = "relu"
    orthogonal: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return MLP(
            self.hidden_sizes, self.num_actions, self.activation, orthogonal=self.orthogonal
        )(obs)


def categorical_sample(key: jax.Array, logits: jax.Array) -> jax.Array:
    """Sample actions int32[...] from logits [..., A]."""
    return jax.random.categorical(key, logits).astype(jnp.int32)


def categorical_log_prob(logits: jax.Array, actions: jax.Array) -> jax.Array:
    """log pi(action) float[...] for logits [..., A] and integer actions [...]."""
    log_probs = jax.nn.log_softmax(logits)
    return jnp.take_along_axis(log_probs, actions[..., None].astype(jnp.int32), axis=-1)[..., 0]


def categorical_entropy(logits: jax.Array) -> jax.Array:
    """Entropy of the categorical distribution, float[...]."""
    log_probs = jax.nn.log_softmax(logits)
    return -jnp.sum(jnp.exp(log_probs) * log_probs, axis=-1)


def categorical_kl(old_logits: jax.Array, new_logits: jax.Array) -> jax.Array:
    """KL(pi_old || pi_new) per state, float[...]."""
    old_log_probs = jax.nn.log_softmax(old_logits)
    new_log_probs = jax.nn.log_softmax(new_logits)
    return jnp.sum(jnp.exp(old_log_probs) * (old_log_probs - new_log_probs), axis=-1)
