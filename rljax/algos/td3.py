"""TD3 (Fujimoto et al. 2018): a deterministic actor, twin Q critics fitted to the clipped
double-Q target with target policy smoothing, and the actor and the targets updated every
`policy_delay`-th gradient step, as one XLA program per config.

Collection, counting and the noise drawn ahead are `rljax.core.off_policy`'s (shared with SAC):
SB3's conventions, every count in env steps over all envs; exploration adds
`exploration_noise` times a unit-variance noise process (white, pink or Ornstein-Uhlenbeck) to
the actor's action in [-1, 1], clipped, and the env receives it rescaled to the Box bounds. At a
time-limit truncation the target bootstraps from the final observation; at a termination not.
"""

from __future__ import annotations

from typing import Any, Callable

import flax.struct
import jax
import jax.numpy as jnp

from rljax.algos import presets
from rljax.algos.registry import check_env_id
from rljax.core import algorithm, normalize, off_policy, replay
from rljax.core.config import NON_NEGATIVE, POSITIVE, POSITIVE_INT, config_dataclass, leaf, static
from rljax.core.networks import QCritic, apply_critics
from rljax.core.policies import to_box
from rljax.core.training import guarded_gradient_step
from rljax.envs import make


@config_dataclass
class Config(off_policy.Config):
    """TD3 hyperparameters: the shared off-policy fields (`rljax.core.off_policy.Config`) and
    TD3's own. Defaults are SB3's TD3 (learning rate 1e-3, batch 256, tau 0.005, 100 random
    steps, policy delay 2, target noise 0.2 clipped at 0.5) with Gaussian exploration of 0.1
    (rl-baselines3-zoo's), at the zoo's Pendulum-v1 budget."""

    ALGORITHM = "TD3"
    ACTION_SPACES = ("Box",)  # a deterministic actor over a 1-D Box
    OBSERVATION_SPACES = ("Box",)  # any shape: flattened for the MLPs

    learning_rate: float = leaf(1e-3, "Adam step size of the actor and the critics",
                                POSITIVE)
    exploration_noise: float = leaf(
        0.1, "scale of the exploration noise added to the actor's action in [-1, 1]", NON_NEGATIVE
    )
    policy_noise: float = leaf(
        0.2, "std of the target policy smoothing noise (in [-1, 1] action units)", NON_NEGATIVE
    )
    noise_clip: float = leaf(0.5, "the smoothing noise is clipped to [-noise_clip, noise_clip]",
                             NON_NEGATIVE)
    policy_delay: int = static(
        2, "gradient steps per actor update; the targets are updated with the actor", POSITIVE_INT
    )

    def __post_init__(self) -> None:
        check_env_id(self)
        off_policy.check_replay_counts(self)

    @property
    def policy_period(self) -> int:
        """Gradient steps between actor and target updates: policy_delay."""
        return self.policy_delay


@flax.struct.dataclass
class TrainState(off_policy.TrainState):
    """Everything a TD3 run needs to continue bit-identically (`rljax.core.off_policy.TrainState`):
    params {"actor", "critic" (twin, leaves [2, ...])}, target_params {"actor", "critic"}."""


def smoothed_target_action(target_action: jax.Array, noise: jax.Array, policy_noise: Any,
                           noise_clip: Any) -> jax.Array:
    """Target policy smoothing: clip(mu'(s') + clip(policy_noise * noise, -c, c), -1, 1),
    float[B, d], for standard normal `noise` [B, d]."""
    smoothing = jnp.clip(policy_noise * noise, -noise_clip, noise_clip)
    return jnp.clip(target_action + smoothing, -1.0, 1.0)


def critic_target(reward: jax.Array, terminated: jax.Array, next_q: jax.Array, gamma: Any
                  ) -> jax.Array:
    """The clipped double-Q target float[B]: y = r + gamma (1 - terminated) min_i Q'_i(s', a~')
    with next_q float[2, B] the target critics at the smoothed target action. s' is the real
    next observation (the final one at a truncation, which bootstraps; a termination does not)."""
    return reward + gamma * (1.0 - terminated.astype(next_q.dtype)) * jnp.min(next_q, axis=0)


def critic_loss(critic_params: dict, batch: replay.Experience, target: jax.Array,
                critic: QCritic) -> tuple[jax.Array, jax.Array]:
    """(sum_i mean_b (Q_i(s_b, a_b) - y_b)^2, mean Q float[]) over both critics (SB3's)."""
    q = apply_critics(critic, critic_params, batch.obs, batch.action)  # [2, B]
    return jnp.sum(jnp.mean(jnp.square(q - target), axis=-1)), jnp.mean(q)


def actor_loss(actor_params: dict, critic_params: dict, obs: jax.Array,
               parts: off_policy.Parts) -> tuple[jax.Array, None]:
    """-mean_b Q_1(s_b, mu(s_b)): the deterministic policy gradient through the first critic."""
    first = jax.tree.map(lambda x: x[0], critic_params)
    return -jnp.mean(parts.critic.apply(first, obs, parts.actor.apply(actor_params, obs))), None


class Parts(off_policy.Parts):
    """The fixed pieces (`rljax.core.off_policy.Parts`); the actor is deterministic."""


def make_parts(config: Config) -> Parts:
    """The env, the deterministic tanh actor, the twin critics' network, Adam."""
    return Parts(*off_policy.make_parts(config, make, stochastic=False))


def init(rng: jax.Array, config: Config) -> TrainState:
    """A fresh run: actor, twin critics, a target of each, Adam states, reset envs, an empty
    buffer."""
    return off_policy.init(TrainState, rng, config, make_parts(config), algorithm.bookkeeping(),
                           target_actor=True)


METRICS = ("critic_loss", "actor_loss", "q_mean")


def update(learner: off_policy.Learner, batch: replay.Experience, normals: jax.Array,
           update_actor: bool, config: Config, parts: Parts) -> tuple[off_policy.Learner, dict]:
    """One gradient step: the critics toward the clipped double-Q target; where `update_actor`
    (a Python bool: every policy_delay-th step) also the actor against the updated first critic
    and the Polyak step of both targets. normals float[1, B, d]: the smoothing noise."""
    params, opt_state, targets = learner.params, learner.opt_state, learner.target_params
    next_action = smoothed_target_action(parts.actor.apply(targets["actor"], batch.next_obs),
                                         normals[0], config.policy_noise, config.noise_clip)
    next_q = apply_critics(parts.critic, targets["critic"], batch.next_obs, next_action)
    target = jax.lax.stop_gradient(
        critic_target(batch.reward, batch.terminated, next_q, config.gamma))
    critic_params, critic_opt, diverged, q_loss, q_mean = guarded_gradient_step(
        critic_loss, parts.optimizer, params["critic"], opt_state["critic"], learner.diverged,
        batch, target, parts.critic)
    dtype = jnp.result_type(float)
    actor_params, actor_opt, pi_loss = params["actor"], opt_state["actor"], jnp.zeros((), dtype)
    if update_actor:
        actor_params, actor_opt, diverged, pi_loss, _ = guarded_gradient_step(
            actor_loss, parts.optimizer, actor_params, actor_opt, diverged,
            critic_params, batch.obs, parts)
        targets = {"actor": off_policy.polyak(actor_params, targets["actor"], config.tau),
                   "critic": off_policy.polyak(critic_params, targets["critic"], config.tau)}
    learner = off_policy.Learner(
        params={"actor": actor_params, "critic": critic_params}, target_params=targets,
        opt_state={"actor": actor_opt, "critic": critic_opt}, diverged=diverged)
    metrics = {"critic_loss": q_loss, "actor_loss": pi_loss, "q_mean": q_mean}
    return learner, {name: value.astype(dtype) for name, value in metrics.items()}


def explore(config: Config, parts: Parts) -> off_policy.Explore:
    """Collection's actions: clip(mu(s) + exploration_noise * noise, -1, 1)."""
    return lambda params, obs, noise: jnp.clip(
        parts.actor.apply(params["actor"], obs) + config.exploration_noise * noise, -1.0, 1.0)


def draw_noise(state: TrainState, count: int, config: Config, parts: Parts) -> off_policy.IterationNoise:
    """The random numbers of the next `count` iterations (`rljax.core.off_policy.draw_noise`):
    one normal draw (the smoothing noise) per gradient step."""
    return off_policy.draw_noise(state, count, config, parts, normals_per_step=1)


def iterate(state: TrainState, config: Config, parts: Parts,
            noise: off_policy.IterationNoise | None = None) -> tuple[TrainState, dict]:
    """One iteration (`rljax.core.off_policy.iterate`): `config.rounds` rounds of train_frequency
    env steps and gradient_steps updates, so that the delayed updates fall on fixed positions.
    Metrics: env_steps, episode_return, episode_length, critic_loss, actor_loss, q_mean (those
    of the iteration's last gradient step, an actor step; 0 before learning starts), diverged."""
    noise = jax.tree.map(lambda x: x[0], draw_noise(state, 1, config, parts)) if noise is None else noise

    def step(learner, batch, normals, update_actor):
        return update(learner, batch, normals, update_actor, config, parts)

    return off_policy.iterate(state, config, parts, noise, explore(config, parts), step, METRICS)


def run(state: TrainState, config: Config, num_iterations: int,
        progress: Callable[[dict[str, jax.Array]], Any] | None = None) -> tuple[TrainState, dict]:
    """`num_iterations` iterations as one `lax.scan` (metrics [num_iterations])."""
    return algorithm.run_iterations(
        iterate, make_parts(config), state, config, num_iterations, progress, draw=draw_noise)


def train(rng: jax.Array, config: Config,
          progress: Callable[[dict[str, jax.Array]], Any] | None = None
          ) -> tuple[TrainState, dict[str, jax.Array]]:
    """A whole TD3 run, `run(init(rng, config), config, config.num_iterations, progress)`:
    `config.num_iterations` iterations of `config.steps_per_iteration` env steps each."""
    return algorithm.train(init, run, rng, config, progress)


def act(config: Config, state: TrainState, obs: jax.Array, key: jax.Array,
        greedy: bool = True) -> jax.Array:
    """Env actions float[N, d] for observations [N, ...] (standardised by the state's frozen
    statistics with `normalize_observations`): the actor's, rescaled (greedy), or with white
    exploration noise of `exploration_noise` added and clipped first."""
    parts = make_parts(config)
    action = parts.actor.apply(state.params["actor"], normalize.observations(state.normalizer, obs))
    if not greedy:
        noise = jax.random.normal(key, action.shape, action.dtype)
        action = jnp.clip(action + config.exploration_noise * noise, -1.0, 1.0)
    return to_box(action, parts.low, parts.high)


def evaluate(key: jax.Array, config: Config, state: TrainState, num_episodes: int = 100,
             greedy: bool = True) -> jax.Array:
    """Undiscounted returns float[num_episodes] of the actor (greedy: its own action)."""
    return algorithm.evaluate(act, make_parts(config), key, config, state, num_episodes,
                              greedy=greedy)


PRESETS = presets.for_algorithm("td3")
"""Tuned Configs per environment (`tuned`), from `rljax.algos.presets`."""


def tuned(env_id: str, **overrides: Any) -> Config:
    """The Config tuned for `env_id` (PRESETS), with `overrides` applied to its fields.

    ValueError if `env_id` has no preset (the message lists those that have one).
    """
    return presets.tuned(Config, "td3", env_id, overrides)
