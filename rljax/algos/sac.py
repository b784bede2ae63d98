"""Soft Actor-Critic (Haarnoja et al. 2018, with the learned temperature of "SAC: algorithms and
applications"): a tanh-squashed Gaussian actor, twin Q critics fitted to the soft TD target
with the smaller target critic, Polyak-averaged targets, and the entropy temperature learned
toward a target entropy (or fixed), as one XLA program per config.

Collection, counting and the noise drawn ahead are `rljax.core.off_policy`'s (shared with TD3):
SB3's conventions, every count in env steps over all envs. Actions live in [-1, 1] (stored so in
the buffer) and reach the env rescaled to the Box bounds. At a time-limit truncation the target
bootstraps from the final observation; at a termination it does not.
"""

from __future__ import annotations

from typing import Any, Callable

import flax.struct
import jax
import jax.numpy as jnp

from rljax.algos import presets
from rljax.algos.registry import check_env_id
from rljax.core import algorithm, normalize, off_policy, replay
from rljax.core.config import BOOL, FINITE, POSITIVE, config_dataclass, leaf, static
from rljax.core.networks import QCritic, apply_critics
from rljax.core.policies import squashed_gaussian_mode, squashed_gaussian_sample, to_box
from rljax.core.training import guarded_gradient_step
from rljax.envs import make


@config_dataclass
class Config(off_policy.Config):
    """SAC hyperparameters: the shared off-policy fields (`rljax.core.off_policy.Config`) and the
    temperature's. Defaults are SB3's SAC (learning rate 3e-4, batch 256, tau 0.005, 100 random
    steps, temperature learned from 1 toward -|A|) at rl-baselines3-zoo's Pendulum-v1 budget."""

    ALGORITHM = "SAC"
    ACTION_SPACES = ("Box",)  # a squashed Gaussian over a 1-D Box
    OBSERVATION_SPACES = ("Box",)  # any shape: flattened for the MLPs

    learn_temperature: bool = static(
        True, "learn the temperature alpha toward the target entropy (False: alpha fixed)", BOOL
    )
    temperature: float = leaf(
        1.0, "entropy temperature alpha: its fixed value, or the learned one's initial value", POSITIVE
    )
    target_entropy_per_action: float = leaf(
        -1.0, "the learned temperature's target entropy per action dimension (-1: -|A|)", FINITE
    )

    def __post_init__(self) -> None:
        check_env_id(self)
        off_policy.check_replay_counts(self)


@flax.struct.dataclass
class TrainState(off_policy.TrainState):
    """Everything a SAC run needs to continue bit-identically (`rljax.core.off_policy.TrainState`):
    params {"actor", "critic" (twin, leaves [2, ...]), "log_alpha"}, target_params {"critic"}."""


def critic_target(reward: jax.Array, terminated: jax.Array, next_q: jax.Array,
                  next_log_prob: jax.Array, gamma: Any, alpha: Any) -> jax.Array:
    """The soft TD target float[B]:

        y = r + gamma (1 - terminated) (min_i Q'_i(s', a') - alpha log pi(a' | s')),  a' ~ pi(s')

    with next_q float[2, B] the target critics at (s', a'). s' is the real next observation (the
    final one at a truncation, which therefore bootstraps; a termination does not).
    """
    soft_value = jnp.min(next_q, axis=0) - alpha * next_log_prob
    return reward + gamma * (1.0 - terminated.astype(soft_value.dtype)) * soft_value


def critic_loss(critic_params: dict, batch: replay.Experience, target: jax.Array,
                critic: QCritic) -> tuple[jax.Array, jax.Array]:
    """(0.5 sum_i mean_b (Q_i(s_b, a_b) - y_b)^2, mean Q float[]) over both critics (SB3's)."""
    q = apply_critics(critic, critic_params, batch.obs, batch.action)  # [2, B]
    return 0.5 * jnp.sum(jnp.mean(jnp.square(q - target), axis=-1)), jnp.mean(q)


def actor_loss(actor_params: dict, critic_params: dict, obs: jax.Array, noise: jax.Array,
               alpha: Any, parts: off_policy.Parts) -> tuple[jax.Array, jax.Array]:
    """(mean_b [alpha log pi(a_b | s_b) - min_i Q_i(s_b, a_b)], log pi float[B]) for the
    reparameterised a_b = tanh(mean + std * noise_b); the gradient flows through a_b."""
    action, log_prob = squashed_gaussian_sample(parts.actor.apply(actor_params, obs), noise)
    q = jnp.min(apply_critics(parts.critic, critic_params, obs, action), axis=0)
    return jnp.mean(alpha * log_prob - q), log_prob


def temperature_loss(log_alpha: jax.Array, log_prob: jax.Array, target_entropy: Any
                     ) -> tuple[jax.Array, None]:
    """-mean_b log(alpha) (log pi(a_b | s_b) + target entropy), log pi held fixed (SB3's):
    its gradient -mean(log pi + target) raises alpha while the policy's entropy -mean(log pi)
    is below the target and lowers it while above."""
    return -jnp.mean(log_alpha * jax.lax.stop_gradient(log_prob + target_entropy)), None


class Parts(off_policy.Parts):
    """The fixed pieces (`rljax.core.off_policy.Parts`); the actor is a squashed Gaussian."""


def make_parts(config: Config) -> Parts:
    """The env, the squashed Gaussian actor, the twin critics' network, Adam."""
    return Parts(*off_policy.make_parts(config, make, stochastic=True))


def init(rng: jax.Array, config: Config) -> TrainState:
    """A fresh run: actor, twin critics and their targets, log(alpha) = log(temperature), Adam
    states, reset envs, an empty buffer."""
    log_alpha = jnp.log(jnp.asarray(config.temperature, jnp.result_type(float)))
    return off_policy.init(TrainState, rng, config, make_parts(config), algorithm.bookkeeping(),
                           extra_params={"log_alpha": log_alpha})


METRICS = ("critic_loss", "actor_loss", "q_mean", "temperature")


def update(learner: off_policy.Learner, batch: replay.Experience, normals: jax.Array,
           update_actor: bool, config: Config, parts: Parts) -> tuple[off_policy.Learner, dict]:
    """One gradient step: critics toward the soft target, then the actor against the updated
    critics, then the temperature, then the target critics' Polyak step; each under the
    divergence rule. normals float[2, B, d]: the draws for a' ~ pi(s') and a ~ pi(s)."""
    params, opt_state, optimizer = learner.params, learner.opt_state, parts.optimizer
    alpha = jnp.exp(params["log_alpha"]) if config.learn_temperature else config.temperature
    next_action, next_log_prob = squashed_gaussian_sample(
        parts.actor.apply(params["actor"], batch.next_obs), normals[0])
    next_q = apply_critics(parts.critic, learner.target_params["critic"], batch.next_obs, next_action)
    target = jax.lax.stop_gradient(critic_target(
        batch.reward, batch.terminated, next_q, next_log_prob, config.gamma, alpha))
    critic_params, critic_opt, diverged, q_loss, q_mean = guarded_gradient_step(
        critic_loss, optimizer, params["critic"], opt_state["critic"], learner.diverged,
        batch, target, parts.critic)
    actor_params, actor_opt, diverged, pi_loss, log_prob = guarded_gradient_step(
        actor_loss, optimizer, params["actor"], opt_state["actor"], diverged,
        critic_params, batch.obs, normals[1], alpha, parts)
    log_alpha, alpha_opt = params["log_alpha"], opt_state["log_alpha"]
    if config.learn_temperature:
        target_entropy = config.target_entropy_per_action * parts.action_dim
        log_alpha, alpha_opt, diverged, _, _ = guarded_gradient_step(
            temperature_loss, optimizer, log_alpha, alpha_opt, diverged, log_prob, target_entropy)
    learner = off_policy.Learner(
        params={"actor": actor_params, "critic": critic_params, "log_alpha": log_alpha},
        target_params={"critic": off_policy.polyak(critic_params, learner.target_params["critic"],
                                                   config.tau)},
        opt_state={"actor": actor_opt, "critic": critic_opt, "log_alpha": alpha_opt},
        diverged=diverged,
    )
    dtype = jnp.result_type(float)
    metrics = {"critic_loss": q_loss, "actor_loss": pi_loss, "q_mean": q_mean,
               "temperature": jnp.asarray(alpha, dtype)}
    return learner, {name: value.astype(dtype) for name, value in metrics.items()}


def explore(config: Config, parts: Parts) -> off_policy.Explore:
    """Collection's actions: tanh(mean + std * noise) with the noise process's values."""
    return lambda params, obs, noise: squashed_gaussian_sample(
        parts.actor.apply(params["actor"], obs), noise)[0]


def draw_noise(state: TrainState, count: int, config: Config, parts: Parts) -> off_policy.IterationNoise:
    """The random numbers of the next `count` iterations (`rljax.core.off_policy.draw_noise`):
    two normal draws per gradient step."""
    return off_policy.draw_noise(state, count, config, parts, normals_per_step=2)


def iterate(state: TrainState, config: Config, parts: Parts,
            noise: off_policy.IterationNoise | None = None) -> tuple[TrainState, dict]:
    """One iteration (`rljax.core.off_policy.iterate`): train_frequency env steps into the
    buffer, then gradient_steps updates once learning has started. Metrics: env_steps,
    episode_return, episode_length, critic_loss, actor_loss, q_mean, temperature (the last
    gradient step's; 0 before learning starts), diverged. `noise`: `draw_noise`'s, one
    iteration's slice (None: drawn here)."""
    if noise is None:
        noise = jax.tree.map(lambda x: x[0], draw_noise(state, 1, config, parts))
    step = lambda learner, batch, normals, flag: update(learner, batch, normals, flag, config, parts)  # noqa: E731
    return off_policy.iterate(state, config, parts, noise, explore(config, parts), step, METRICS)


def run(state: TrainState, config: Config, num_iterations: int,
        progress: Callable[[dict[str, jax.Array]], Any] | None = None) -> tuple[TrainState, dict]:
    """`num_iterations` iterations as one `lax.scan`, the random numbers drawn in blocks;
    metrics have leading axis [num_iterations]. Two calls of n and m iterations give bitwise
    the run of one call of n + m."""
    parts = make_parts(config)
    return algorithm.run_iterations(iterate, parts, state, config, num_iterations, progress,
                                    draw=draw_noise)


def train(rng: jax.Array, config: Config,
          progress: Callable[[dict[str, jax.Array]], Any] | None = None
          ) -> tuple[TrainState, dict[str, jax.Array]]:
    """A whole SAC run: `run(init(rng, config), config, config.num_iterations, progress)`."""
    return algorithm.train(init, run, rng, config, progress)


def act(config: Config, state: TrainState, obs: jax.Array, key: jax.Array,
        greedy: bool = True) -> jax.Array:
    """Env actions float[N, d] for observations [N, ...] (standardised by the state's frozen
    statistics with `normalize_observations`): the rescaled tanh(mean) (greedy), or a rescaled
    squashed Gaussian sample."""
    parts = make_parts(config)
    dist = parts.actor.apply(state.params["actor"], normalize.observations(state.normalizer, obs))
    if greedy:
        action = squashed_gaussian_mode(dist)
    else:
        action, _ = squashed_gaussian_sample(dist, jax.random.normal(key, dist.mean.shape, dist.mean.dtype))
    return to_box(action, parts.low, parts.high)


def evaluate(key: jax.Array, config: Config, state: TrainState, num_episodes: int = 100,
             greedy: bool = True) -> jax.Array:
    """Undiscounted returns float[num_episodes] of complete episodes under the actor: greedy,
    the rescaled tanh of its Gaussian's mean; otherwise its squashed samples."""
    return algorithm.evaluate(act, make_parts(config), key, config, state, num_episodes,
                              greedy=greedy)


PRESETS = presets.for_algorithm("sac")
"""Tuned Configs per environment (`tuned`), from `rljax.algos.presets`."""


def tuned(env_id: str, **overrides: Any) -> Config:
    """SAC's Config tuned for `env_id` (PRESETS, budget included), `overrides` applied to its
    fields; ValueError if `env_id` has no preset (listing those that have one)."""
    return presets.tuned(Config, "sac", env_id, overrides)
