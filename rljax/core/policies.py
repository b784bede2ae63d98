"""Policy heads: the action distribution an actor's output stands for, chosen from the action space.

`head_for(env.action_space(params))` gives `Categorical(n)` for `Discrete(n)` (the actor outputs
n logits) and `Gaussian(d, low, high)` for a 1-D `Box` of d actions (the actor outputs d means).
Both answer the same questions (sample, log_prob, entropy, kl, mode, to_env, act), so PPO,
REINFORCE and their `act`/`evaluate` share one code path for either kind of action.

The Gaussian's log standard deviation is state-independent: one learned vector of d
parameters, initialised to 0 (std 1), beside the state-dependent mean. That is the default of
PureJaxRL, CleanRL and SB3's PPO/A2C, which are the figures rljax is compared with; it keeps the
exploration noise the same in every state, so the entropy bonus acts uniformly and an unfamiliar
observation cannot send the std to 0 or infinity; and on-policy methods gain little from a
state-dependent std (it matters for max-entropy off-policy methods: SAC's tanh-squashed Gaussian,
`squashed_gaussian_sample`, has one).

Bounds: an action a ~ N(mean, std) is sampled unbounded, and that unclipped sample is what the
rollout stores and what log_prob, the PPO ratio and the entropy are about; the environment is
stepped with clip(a, low, high) (`to_env`). This is CleanRL's and PureJaxRL's rule. It treats
the clip as part of the environment, so the gradient is the unbiased gradient of that clipped
environment's return; its cost is that samples beyond a bound all act alike. (A tanh squash
would need the log-det-Jacobian correction and moves the greedy action off the mean.) The
greedy action is the clipped mean, so evaluation and rendering follow the same rule.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from rljax.envs._gymnax import spaces

_LOG_2PI = math.log(2.0 * math.pi)


class GaussianParams(NamedTuple):
    """A diagonal Gaussian over d actions; leaves [..., d]."""

    mean: jax.Array  # [..., d]
    log_std: jax.Array  # [..., d] (the learned [d] vector broadcast to the mean's shape)


class PolicyHead:
    """What every head provides; `dist` is the actor network's output for that head."""

    output_dim: int  # actor outputs per state: logits (categorical) or means (Gaussian)
    log_std_init: float | None  # the learned log-std vector's initial value; None: no log-std

    def sample(self, key: jax.Array, dist: Any) -> jax.Array:
        """Actions drawn from `dist`: int32[...] or float[..., d] (unclipped).

        The same as `sample_from_noise(dist, noise(key, batch_shape, dtype))`.
        """
        raise NotImplementedError

    def noise(self, key: jax.Array, batch_shape: tuple[int, ...], dtype: Any) -> jax.Array:
        """The random numbers `sample` draws for `batch_shape` states: float[*batch_shape, k].

        Drawn ahead (for a whole rollout at once) and given to `sample_from_noise`, they make
        the same actions as `sample` with the same key.
        """
        raise NotImplementedError

    def sample_from_noise(self, dist: Any, noise: jax.Array) -> jax.Array:
        """Actions from `dist` and pre-drawn `noise` (of `noise`), as `sample` makes them."""
        raise NotImplementedError

    def log_prob(self, dist: Any, action: jax.Array) -> jax.Array:
        """log pi(action), float[...]."""
        raise NotImplementedError

    def entropy(self, dist: Any) -> jax.Array:
        """Entropy of `dist`, float[...]."""
        raise NotImplementedError

    def kl(self, old: Any, new: Any) -> jax.Array:
        """KL(old || new) per state, float[...]."""
        raise NotImplementedError

    def mode(self, dist: Any) -> jax.Array:
        """The most probable action (before `to_env`)."""
        raise NotImplementedError

    def to_env(self, action: jax.Array) -> jax.Array:
        """The action as the environment receives it (the Gaussian's is clipped to the bounds)."""
        return action

    def act(self, key: jax.Array, dist: Any, greedy: bool) -> jax.Array:
        """An environment action: `to_env(mode)` if `greedy`, else `to_env(sample)`."""
        action = self.mode(dist) if greedy else self.sample(key, dist)
        return self.to_env(action)


@dataclasses.dataclass(frozen=True)
class Categorical(PolicyHead):
    """A categorical over `num_actions` actions; `dist` is logits float[..., num_actions]."""

    num_actions: int
    log_std_init: float | None = None

    @property
    def output_dim(self) -> int:
        return self.num_actions

    def sample(self, key: jax.Array, dist: jax.Array) -> jax.Array:
        return self.sample_from_noise(dist, self.noise(key, dist.shape[:-1], dist.dtype))

    def noise(self, key: jax.Array, batch_shape: tuple[int, ...], dtype: Any) -> jax.Array:
        """Gumbel(0, 1) noise float[*batch_shape, num_actions] (the Gumbel-max trick)."""
        return jax.random.gumbel(key, tuple(batch_shape) + (self.num_actions,), dtype)

    def sample_from_noise(self, dist: jax.Array, noise: jax.Array) -> jax.Array:
        """argmax(logits + Gumbel noise): a draw from softmax(logits), int32[...]."""
        return jnp.argmax(dist + noise, axis=-1).astype(jnp.int32)

    def log_prob(self, dist: jax.Array, action: jax.Array) -> jax.Array:
        log_probs = jax.nn.log_softmax(dist)
        return jnp.take_along_axis(log_probs, action[..., None].astype(jnp.int32), axis=-1)[..., 0]

    def entropy(self, dist: jax.Array) -> jax.Array:
        log_probs = jax.nn.log_softmax(dist)
        return -jnp.sum(jnp.exp(log_probs) * log_probs, axis=-1)

    def kl(self, old: jax.Array, new: jax.Array) -> jax.Array:
        old_log_probs = jax.nn.log_softmax(old)
        new_log_probs = jax.nn.log_softmax(new)
        return jnp.sum(jnp.exp(old_log_probs) * (old_log_probs - new_log_probs), axis=-1)

    def mode(self, dist: jax.Array) -> jax.Array:
        return jnp.argmax(dist, axis=-1).astype(jnp.int32)


@dataclasses.dataclass(frozen=True)
class Gaussian(PolicyHead):
    """A diagonal Gaussian over `action_dim` actions with a state-independent learned log-std.

    `dist` is `GaussianParams(mean, log_std)`, leaves [..., action_dim]. `low` and `high` are
    the Box bounds per action (tuples, so the head is hashable and static).

        log pi(a) = sum_i [ -(a_i - mu_i)^2 / (2 sigma_i^2) - log sigma_i - log(2 pi) / 2 ]
        H         = sum_i [ log sigma_i + (1 + log(2 pi)) / 2 ]
        KL(p||q)  = sum_i [ log(sigma_q/sigma_p) + (sigma_p^2 + (mu_p - mu_q)^2)/(2 sigma_q^2) - 1/2 ]
    """

    action_dim: int
    low: tuple[float, ...]
    high: tuple[float, ...]
    log_std_init: float | None = 0.0

    @property
    def output_dim(self) -> int:
        return self.action_dim

    def sample(self, key: jax.Array, dist: GaussianParams) -> jax.Array:
        return self.sample_from_noise(dist, self.noise(key, dist.mean.shape[:-1], dist.mean.dtype))

    def noise(self, key: jax.Array, batch_shape: tuple[int, ...], dtype: Any) -> jax.Array:
        """Standard normal noise float[*batch_shape, action_dim]."""
        return jax.random.normal(key, tuple(batch_shape) + (self.action_dim,), dtype)

    def sample_from_noise(self, dist: GaussianParams, noise: jax.Array) -> jax.Array:
        """mean + sigma * noise, float[..., d] (unclipped)."""
        return dist.mean + jnp.exp(dist.log_std) * noise

    def log_prob(self, dist: GaussianParams, action: jax.Array) -> jax.Array:
        z = (action - dist.mean) * jnp.exp(-dist.log_std)
        return jnp.sum(-0.5 * jnp.square(z) - dist.log_std - 0.5 * _LOG_2PI, axis=-1)

    def entropy(self, dist: GaussianParams) -> jax.Array:
        return jnp.sum(dist.log_std + 0.5 * (1.0 + _LOG_2PI), axis=-1)

    def kl(self, old: GaussianParams, new: GaussianParams) -> jax.Array:
        variance_ratio = jnp.exp(2.0 * (old.log_std - new.log_std))
        mean_term = jnp.square(old.mean - new.mean) * jnp.exp(-2.0 * new.log_std)
        return jnp.sum(
            new.log_std - old.log_std + 0.5 * (variance_ratio + mean_term - 1.0), axis=-1
        )

    def mode(self, dist: GaussianParams) -> jax.Array:
        return dist.mean

    def to_env(self, action: jax.Array) -> jax.Array:
        low = jnp.asarray(self.low, action.dtype)
        high = jnp.asarray(self.high, action.dtype)
        return jnp.clip(action, low, high)


# Where a state-dependent log-std is clipped (SB3's LOG_STD_MIN and LOG_STD_MAX for SAC): below
# e^-20 the density overflows, above e^2 the squashed samples are all at the bounds.
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


def squashed_gaussian_sample(dist: GaussianParams, noise: jax.Array) -> tuple[jax.Array, jax.Array]:
    """A tanh-squashed Gaussian draw and its log-density: (a float[..., d] in (-1, 1), log pi(a)
    float[...]) for u = mean + exp(log_std) * noise, a = tanh(u) (SAC's policy).

        log pi(a) = sum_i [ log N(u_i; mean_i, std_i) - log(1 - tanh(u_i)^2) ]

    (the change of variables a = tanh(u), whose Jacobian is diagonal with entries 1 - tanh(u)^2),
    with log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), exact and finite where tanh(u)
    rounds to +-1. The density is of the action in (-1, 1); the env's action
    `to_box(a, low, high)` has density log pi(a) - sum_i log((high_i - low_i) / 2).
    """
    std = jnp.exp(dist.log_std)
    u = dist.mean + std * noise
    gaussian = -0.5 * jnp.square(noise) - dist.log_std - 0.5 * _LOG_2PI
    log_det = 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))
    return jnp.tanh(u), jnp.sum(gaussian - log_det, axis=-1)


def squashed_gaussian_mode(dist: GaussianParams) -> jax.Array:
    """The squashed Gaussian's deterministic action tanh(mean), float[..., d] (SAC's greedy
    action: the image of the Gaussian's mode, as SB3's and CleanRL's evaluation take it)."""
    return jnp.tanh(dist.mean)


def to_box(action: jax.Array, low: Any, high: Any) -> jax.Array:
    """An action in [-1, 1]^d rescaled to the Box [low, high]: low + (a + 1) (high - low) / 2."""
    low = jnp.asarray(low, action.dtype)
    high = jnp.asarray(high, action.dtype)
    return low + (action + 1.0) * (0.5 * (high - low))


# ---------------------------------------------------------------------------------------------
# Spaces: what they are called in messages, and which head a space gets
# ---------------------------------------------------------------------------------------------


def greedy_action(q_values: jax.Array) -> jax.Array:
    """Actions int32[...] from Q [..., A]: argmax (the first maximiser on ties)."""
    return jnp.argmax(q_values, axis=-1).astype(jnp.int32)


def q_network_action(
    q_values: jax.Array, key: jax.Array, greedy: bool, epsilon: float | jax.Array
) -> jax.Array:
    """What a Q-learner's `act` returns for Q [N, A]: `greedy_action`, or `epsilon_greedy`."""
    return greedy_action(q_values) if greedy else epsilon_greedy(key, q_values, epsilon)


def epsilon_greedy(key: jax.Array, q_values: jax.Array, epsilon: jax.Array) -> jax.Array:
    """Actions int32[N] from Q [N, A]: uniformly random with probability epsilon, else argmax."""
    explore, random_action = exploration_noise(key, q_values.shape[:-1], q_values.shape[-1])
    return epsilon_greedy_from_noise(q_values, epsilon, explore, random_action)


def exploration_noise(key: jax.Array, batch_shape: tuple[int, ...], num_actions: int):
    """(uniform float[*batch_shape], random actions int32[*batch_shape]): what
    `epsilon_greedy` draws from `key`, for drawing ahead."""
    explore_key, action_key = jax.random.split(key)
    random_action = jax.random.randint(action_key, batch_shape, 0, num_actions, jnp.int32)
    return jax.random.uniform(explore_key, batch_shape), random_action


def epsilon_greedy_from_noise(
    q_values: jax.Array, epsilon: jax.Array, explore: jax.Array, random_action: jax.Array
) -> jax.Array:
    """`epsilon_greedy` with its noise given: random_action where explore < epsilon, else argmax."""
    return jnp.where(explore < epsilon, random_action, greedy_action(q_values))


def _bound(values: Any) -> str:
    """A Box bound in 6 significant digits: one number if every entry is the same, else a list."""
    array = np.asarray(values, dtype=float)
    if array.size and np.all(array == array.flat[0]):
        return f"{array.flat[0]:.6g}"
    return "[" + ", ".join(f"{v:.6g}" for v in array.flat) + "]"


def describe_space(space: Any) -> str:
    """A short readable name for a gymnax space, e.g. 'Box(low=-2.0, high=2.0, shape=(1,))'."""
    if isinstance(space, spaces.Discrete):
        return f"Discrete({int(space.n)})"
    if isinstance(space, spaces.Box):
        return f"Box(low={_bound(space.low)}, high={_bound(space.high)}, shape={tuple(space.shape)})"
    if isinstance(space, spaces.Dict):
        return f"Dict(keys={sorted(space.spaces)})"
    if isinstance(space, spaces.Tuple):
        return f"Tuple(of {len(space.spaces)} spaces)"
    return type(space).__name__


def action_kind(space: Any) -> str:
    """'Discrete', 'Box' (1-D, one entry per action) or the space's own description."""
    if isinstance(space, spaces.Discrete):
        return "Discrete"
    if isinstance(space, spaces.Box) and len(space.shape) == 1:
        return "Box"
    return describe_space(space)


def observation_kind(space: Any) -> str:
    """'Discrete', 'Box' (any shape: the MLPs flatten it) or the space's own description."""
    if isinstance(space, spaces.Discrete):
        return "Discrete"
    if isinstance(space, spaces.Box):
        return "Box"
    return describe_space(space)


def head_for(action_space: Any) -> Categorical | Gaussian:
    """The policy head for an action space: Categorical(n) for Discrete(n), Gaussian for a 1-D Box.

    Raises ValueError for anything else (Dict, Tuple, a Box that is not 1-D).
    """
    kind = action_kind(action_space)
    if kind == "Discrete":
        return Categorical(int(action_space.n))
    if kind == "Box":
        (action_dim,) = action_space.shape
        low = np.broadcast_to(np.asarray(action_space.low, float), (action_dim,))
        high = np.broadcast_to(np.asarray(action_space.high, float), (action_dim,))
        return Gaussian(int(action_dim), tuple(low.tolist()), tuple(high.tolist()))
    raise ValueError(
        f"no policy head for the action space {kind}: allowed are Discrete and a 1-D Box"
    )
