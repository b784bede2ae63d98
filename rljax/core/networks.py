"""Flax networks for policies, values, actor-critics and Q-functions: MLPs, after a small CNN
torso for image observations.

Every network maps observations [..., *obs_shape] to outputs [..., k]; leading axes are free.
The torso comes from the observation's rank (`obs_ndim`): an image [H, W, C] (MinAtar's
[10, 10, C]) goes through `ConvTorso` (MinAtar's and purejaxql's one 3x3 convolution of 16
filters, then ReLU) and is flattened; any other observation with more than one axis is
flattened to one vector; a non-float one (bsuite's int32 grids) is cast to float first.
A policy's output is what its head (`rljax.core.policies`) reads: logits [..., A] for a categorical,
`GaussianParams(mean, log_std)` [..., d] for a Gaussian (`log_std_init` not None).
"""

from __future__ import annotations

import math
from typing import Any, Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from rljax.core.policies import LOG_STD_MAX, LOG_STD_MIN, GaussianParams

ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "tanh": nn.tanh,
    "relu": nn.relu,
}


def activation_fn(name: str) -> Callable[[jax.Array], jax.Array]:
    """The activation called `name`; ValueError lists the allowed names."""
    if name not in ACTIVATIONS:
        raise ValueError(f"activation {name!r} is unknown: allowed are {', '.join(ACTIVATIONS)}")
    return ACTIVATIONS[name]


def flatten_observations(obs: jax.Array, obs_ndim: int) -> jax.Array:
    """obs [..., *obs_shape] with `obs_ndim` trailing observation axes -> float[..., prod(obs_shape)].

    A 1-D float observation passes through untouched.
    """
    if not jnp.issubdtype(obs.dtype, jnp.floating):
        obs = obs.astype(jnp.result_type(float))
    if obs_ndim == 1:
        return obs
    leading = obs.shape[: obs.ndim - obs_ndim]
    return obs.reshape(leading + (math.prod(obs.shape[obs.ndim - obs_ndim :]),))


# Observations of this rank are images [H, W, C] and go through `ConvTorso`.
IMAGE_NDIM = 3


def normalization(layer_norm: bool, batch_norm: bool, train: bool, index: int | None = None):
    """The normalisation a hidden layer applies: LayerNorm, BatchNorm (batch statistics with
    `train`, running averages without) or none (the identity). `index` names the layer as flax
    would (LayerNorm_0, BatchNorm_1, ...), so parameter trees keep their paths; None leaves
    naming to flax. Parameters are float32, or float64 under x64."""
    dtype = jnp.result_type(float)
    if layer_norm and batch_norm:
        raise ValueError("layer_norm and batch_norm are exclusive: pick one normalisation")
    if layer_norm:
        return nn.LayerNorm(param_dtype=dtype, name=None if index is None else f"LayerNorm_{index}")
    if batch_norm:
        # running averages in the parameters' dtype (flax's default keeps them float32, which
        # under x64 would change dtype at the first update)
        return nn.BatchNorm(use_running_average=not train, param_dtype=dtype,
                            force_float32_reductions=False,
                            name=None if index is None else f"BatchNorm_{index}")
    return lambda x: x


class ConvTorso(nn.Module):
    """One convolution over image observations: obs [..., H, W, C] -> float[..., (H-k+1)(W-k+1)F].

    MinAtar's network (Young and Tian 2019) and purejaxql's `pqn_minatar.py`: `features` filters
    of `kernel` x `kernel`, stride 1, no padding (VALID), He-normal kernels, zero biases, then
    (with `layer_norm`, purejaxql's) a LayerNorm over the filters, then ReLU, then flattened.
    Leading axes are free; parameters are float32 (float64 under x64).
    """

    features: int = 16
    kernel: int = 3
    layer_norm: bool = False
    batch_norm: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array, train: bool = False) -> jax.Array:
        dtype = jnp.result_type(float)
        if not jnp.issubdtype(obs.dtype, jnp.floating):
            obs = obs.astype(dtype)
        leading, image = obs.shape[:-IMAGE_NDIM], obs.shape[-IMAGE_NDIM:]
        x = obs.reshape((-1, *image))
        x = nn.Conv(self.features, (self.kernel, self.kernel), strides=1, padding="VALID",
                    kernel_init=nn.initializers.he_normal(), param_dtype=dtype)(x)
        x = normalization(self.layer_norm, self.batch_norm, train)(x)
        x = nn.relu(x)
        return x.reshape((*leading, math.prod(x.shape[1:])))


def observation_features(obs: jax.Array, obs_ndim: int, torso: nn.Module | None,
                         **torso_kwargs: Any) -> jax.Array:
    """obs [..., *obs_shape] -> float[..., F]: through `torso` (a `ConvTorso`, for images, called
    with `torso_kwargs`), else `flatten_observations` (`torso_kwargs` unused)."""
    if torso is not None:
        return torso(obs, **torso_kwargs)
    return flatten_observations(obs, obs_ndim)


def image_torso(obs_ndim: int, layer_norm: bool = False, batch_norm: bool = False) -> ConvTorso | None:
    """A `ConvTorso` for image observations (`obs_ndim` = IMAGE_NDIM), else None (flattened).
    Call it inside a module's `setup` or `nn.compact` body, where it becomes a submodule."""
    if obs_ndim != IMAGE_NDIM:
        return None
    return ConvTorso(layer_norm=layer_norm, batch_norm=batch_norm)


def _policy_output(outputs: jax.Array, log_std: jax.Array | None) -> jax.Array | GaussianParams:
    """Logits as they are, or the means with the learned log-std broadcast beside them."""
    if log_std is None:
        return outputs
    return GaussianParams(outputs, jnp.broadcast_to(log_std, outputs.shape).astype(outputs.dtype))


def _log_std_param(module: nn.Module, log_std_init: float | None, action_dim: int):
    """The state-independent log-std vector [action_dim] (Gaussian heads), or None."""
    if log_std_init is None:
        return None
    return module.param("log_std", nn.initializers.constant(log_std_init), (action_dim,))


# Layers with at most this many outputs (policy, value and Q heads) are computed one output at
# a time: a CPU multiplies [B, h] by a vector far faster than by a [h, 2] matrix.
NARROW_OUTPUTS = 4


def linear(x: jax.Array, kernel: jax.Array, bias: jax.Array) -> jax.Array:
    """x @ kernel + bias: x [..., in], kernel [in, out], bias [out] -> [..., out].

    The same function as a dense layer, computed the way XLA's CPU backend runs fastest at RL
    sizes (measured in benchmarks/README.md): a narrow layer as one matrix-vector product per
    output, a wide one with a weight gradient whose operands are laid out for a plain
    matrix product (`_wide_linear`).
    """
    if kernel.shape[1] <= NARROW_OUTPUTS:
        columns = [x @ kernel[:, j] for j in range(kernel.shape[1])]
        return jnp.stack(columns, axis=-1) + bias
    return _wide_linear(x, kernel, bias)


@jax.custom_vjp
def _wide_linear(x: jax.Array, kernel: jax.Array, bias: jax.Array) -> jax.Array:
    return x @ kernel + bias


def _wide_linear_forward(x, kernel, bias):
    return x @ kernel + bias, (x, kernel)


def _wide_linear_backward(residuals, grad):
    x, kernel = residuals
    rows = x.reshape(-1, x.shape[-1])
    grad_rows = grad.reshape(-1, grad.shape[-1])
    # x^T g contracts over the batch, the leading axis of both: XLA folds a plain transpose
    # into the product, which then runs as a transposed-operand GEMM about half as fast on a
    # CPU; the barrier keeps the transpose a copy, so the product is an ordinary one.
    kernel_grad = jax.lax.optimization_barrier(rows.T) @ grad_rows
    return grad @ kernel.T, kernel_grad.astype(kernel.dtype), grad_rows.sum(axis=0).astype(kernel.dtype)


_wide_linear.defvjp(_wide_linear_forward, _wide_linear_backward)


class Linear(nn.Module):
    """A dense layer (flax `nn.Dense`'s parameters: kernel [in, features], bias [features])
    computed by `linear`."""

    features: int
    kernel_init: Callable = nn.initializers.lecun_normal()
    bias_init: Callable = nn.initializers.zeros
    param_dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        kernel = self.param("kernel", self.kernel_init, (x.shape[-1], self.features), self.param_dtype)
        bias = self.param("bias", self.bias_init, (self.features,), self.param_dtype)
        dtype = jnp.result_type(x, kernel)
        return linear(x.astype(dtype), kernel.astype(dtype), bias.astype(dtype))


class MLP(nn.Module):
    """Dense layers with `activation` between them, then a linear head of `out_dim`.

    With `orthogonal=True` (the PPO convention) hidden kernels are orthogonal with gain
    sqrt(2) and the head's with `head_scale`; biases are zero. Otherwise flax's defaults.
    With `layer_norm` every hidden layer is dense -> LayerNorm (flax's, epsilon 1e-6, learned
    scale and bias) -> activation (PQN's network, purejaxql's `norm_type: layer_norm`); with
    `batch_norm`, BatchNorm there instead (flax's, momentum 0.99, epsilon 1e-5; purejaxql's
    `norm_type: batch_norm`): called with `train=True` it normalises by the batch's statistics
    and updates its running averages (the `batch_stats` collection, which the caller makes
    mutable), otherwise by the running averages.
    Parameters are float32, or float64 under `jax_enable_x64` (flax's default would keep them
    float32 there, and optax then mixes float64 hyperparameters with float32 gradients).
    Returns float[..., out_dim].
    """

    hidden_sizes: Sequence[int]
    out_dim: int
    activation: str = "tanh"
    orthogonal: bool = True
    head_scale: float = 1.0
    layer_norm: bool = False
    batch_norm: bool = False

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        act = activation_fn(self.activation)
        for index, size in enumerate(self.hidden_sizes):
            x = self._dense(size, math.sqrt(2.0), index)(x)
            x = normalization(self.layer_norm, self.batch_norm, train, index)(x)
            x = act(x)
        return self._dense(self.out_dim, self.head_scale, len(self.hidden_sizes))(x)

    def _dense(self, features: int, scale: float, index: int) -> Linear:
        # named as nn.Dense layers are, so parameter trees (and checkpoints) keep their paths
        param_dtype = jnp.result_type(float)
        name = f"Dense_{index}"
        if self.orthogonal:
            return Linear(
                features,
                kernel_init=nn.initializers.orthogonal(scale),
                bias_init=nn.initializers.zeros,
                param_dtype=param_dtype,
                name=name,
            )
        return Linear(features, param_dtype=param_dtype, name=name)


class ActorCritic(nn.Module):
    """Separate actor and critic torsos: obs [..., *obs_shape] -> (dist, value [...]).

    `dist` is logits [..., num_actions], or with `log_std_init` set (a Gaussian head)
    `GaussianParams` whose mean [..., num_actions] is the actor's output and whose log-std is
    one learned vector, initialised to `log_std_init`.
    """

    num_actions: int  # actor outputs: logits (categorical) or means (Gaussian)
    actor_hidden: Sequence[int] = (64, 64)
    critic_hidden: Sequence[int] = (64, 64)
    activation: str = "tanh"
    log_std_init: float | None = None
    obs_ndim: int = 1

    def setup(self) -> None:
        self.actor = MLP(self.actor_hidden, self.num_actions, self.activation, head_scale=0.01)
        self.critic = MLP(self.critic_hidden, 1, self.activation, head_scale=1.0)
        self.log_std = _log_std_param(self, self.log_std_init, self.num_actions)
        # image observations: a convolution per torso (separate, as the MLPs are)
        self.actor_conv = image_torso(self.obs_ndim)
        self.critic_conv = image_torso(self.obs_ndim)

    def __call__(self, obs: jax.Array) -> tuple[jax.Array | GaussianParams, jax.Array]:
        return self.distribution(obs), self.value(obs)

    def value(self, obs: jax.Array) -> jax.Array:
        """V(obs), float[...]."""
        return self.critic(observation_features(obs, self.obs_ndim, self.critic_conv))[..., 0]

    def distribution(self, obs: jax.Array) -> jax.Array | GaussianParams:
        """The policy head's input: logits [..., A] or GaussianParams [..., d]."""
        features = observation_features(obs, self.obs_ndim, self.actor_conv)
        return _policy_output(self.actor(features), self.log_std)

    def logits(self, obs: jax.Array) -> jax.Array | GaussianParams:
        """Policy logits, float[..., A] (the categorical name of `distribution`)."""
        return self.distribution(obs)


class PolicyNetwork(nn.Module):
    """A policy: obs [..., *obs_shape] -> logits [..., A] (or GaussianParams, see ActorCritic)."""

    num_actions: int  # outputs: logits (categorical) or means (Gaussian)
    hidden_sizes: Sequence[int] = (64, 64)
    activation: str = "tanh"
    log_std_init: float | None = None
    obs_ndim: int = 1

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array | GaussianParams:
        obs = observation_features(obs, self.obs_ndim, image_torso(self.obs_ndim))
        outputs = MLP(self.hidden_sizes, self.num_actions, self.activation, head_scale=0.01)(obs)
        return _policy_output(outputs, _log_std_param(self, self.log_std_init, self.num_actions))


class ValueNetwork(nn.Module):
    """A state-value function: obs [..., *obs_shape] -> V [...]."""

    hidden_sizes: Sequence[int] = (64, 64)
    activation: str = "tanh"
    obs_ndim: int = 1

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        obs = observation_features(obs, self.obs_ndim, image_torso(self.obs_ndim))
        return MLP(self.hidden_sizes, 1, self.activation, head_scale=1.0)(obs)[..., 0]


class QNetwork(nn.Module):
    """Action values: obs [..., *obs_shape] -> Q [..., A] (DQN: 120-84 ReLU, flax default init;
    PQN: `layer_norm`, or `batch_norm`, in the torso and every hidden layer; `train` as `MLP`'s)."""

    num_actions: int
    hidden_sizes: Sequence[int] = (120, 84)
    activation: str = "relu"
    orthogonal: bool = False
    obs_ndim: int = 1
    layer_norm: bool = False
    batch_norm: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array, train: bool = False) -> jax.Array:
        torso = image_torso(self.obs_ndim, self.layer_norm, self.batch_norm)
        features = observation_features(obs, self.obs_ndim, torso, train=train)
        return MLP(
            self.hidden_sizes, self.num_actions, self.activation, orthogonal=self.orthogonal,
            layer_norm=self.layer_norm, batch_norm=self.batch_norm,
        )(features, train)


class ContinuousActor(nn.Module):
    """An off-policy actor over d Box actions in [-1, 1] (rescaled to the bounds outside).

    `stochastic` (SAC): obs -> `GaussianParams(mean, log_std)` [..., d], both from the torso,
    the log-std clipped to [LOG_STD_MIN, LOG_STD_MAX], for `squashed_gaussian_sample`.
    Deterministic (TD3): obs -> tanh(MLP(obs)) float[..., d]. ReLU, flax's default init.
    """

    action_dim: int
    hidden_sizes: Sequence[int] = (256, 256)
    stochastic: bool = False
    obs_ndim: int = 1

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array | GaussianParams:
        obs = flatten_observations(obs, self.obs_ndim)
        width = 2 * self.action_dim if self.stochastic else self.action_dim
        outputs = MLP(self.hidden_sizes, width, "relu", orthogonal=False)(obs)
        if not self.stochastic:
            return jnp.tanh(outputs)
        mean, log_std = outputs[..., : self.action_dim], outputs[..., self.action_dim :]
        return GaussianParams(mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX))


class QCritic(nn.Module):
    """An action value Q(s, a): obs [..., *obs_shape] and action [..., d] -> float[...], an MLP
    of ReLU layers (flax's default init) over their concatenation (SB3's and CleanRL's critic)."""

    hidden_sizes: Sequence[int] = (256, 256)
    obs_ndim: int = 1

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        obs = flatten_observations(obs, self.obs_ndim)
        inputs = jnp.concatenate([obs, action.astype(obs.dtype)], axis=-1)
        return MLP(self.hidden_sizes, 1, "relu", orthogonal=False)(inputs)[..., 0]


def init_critics(critic: nn.Module, key: jax.Array, obs: jax.Array, action: jax.Array,
                 count: int = 2) -> dict:
    """`count` independently initialised critics' parameters, stacked: leaves [count, ...]."""
    return jax.vmap(lambda k: critic.init(k, obs, action))(jax.random.split(key, count))


def apply_critics(critic: nn.Module, params: dict, obs: jax.Array, action: jax.Array) -> jax.Array:
    """Every stacked critic at once, one batched product per layer: Q float[count, ...] for
    params with leaves [count, ...], obs [..., *obs_shape] and action [..., d] shared by all."""
    return jax.vmap(critic.apply, in_axes=(0, None, None))(params, obs, action)
