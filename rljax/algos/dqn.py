"""DQN: a Q-network fitted to r + gamma * max_a' Q_target(s', a') from a replay buffer, acting
epsilon-greedily, with a periodically copied (or Polyak-averaged) target network.

A whole run is one `lax.scan` over iterations; the replay buffer lives in the carry.

Counting follows CleanRL's `dqn_jax.py` and PureJaxRL's `dqn.py`: every count is in environment
steps summed over all N environments (what `metrics["env_steps"]` reports).
- One *iteration* is `train_frequency / num_envs` vectorised steps of the N environments (their
  transitions go into the buffer) followed by at most one gradient step. So there is exactly one
  gradient step per `train_frequency` env steps, as in CleanRL (one env, a step every 10) and
  PureJaxRL (10 envs, `timesteps % 10 == 0` holds at every vectorised step).
- The gradient step happens (`lax.cond`) when the env steps taken so far, this iteration's
  included, exceed `learning_starts`: with the defaults, first at 10_010 steps, 49_000 in all.
- The target network is updated right after the gradient step whenever the env steps so far are
  a multiple of `target_update_interval` (and learning has started): every 500 env steps = every
  50 gradient steps by default, 980 updates in all. `tau = 1` copies, `tau < 1` is Polyak averaging
  target <- tau * online + (1 - tau) * target.
- epsilon at env step t (steps taken before the vectorised step that acts) is
  epsilon_start + (epsilon_end - epsilon_start) * min(t / epsilon_decay_steps, 1).

With `normalize_observations` / `normalize_rewards` (`rljax.core.normalize`, off by default) the
buffer keeps the env's observations and rewards, as SAC's and TD3's does: the policy acts on, and
every sampled batch is normalised by, the statistics of the iteration's start; the iteration's
steps are merged in at its end.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import optax

from rljax.envs import make
from rljax.core import normalize, replay
from rljax.algos import presets
from rljax.algos.registry import check_env_id
from rljax.core import algorithm
from rljax.core.config import (
    BOOL,
    HALF_OPEN_UNIT,
    HIDDEN_SIZES,
    POSITIVE,
    POSITIVE_INT,
    UNIT_INTERVAL,
    IterationCounts,
    config_dataclass,
    leaf,
    python_number,
    static,
)
from rljax.core.networks import QNetwork
from rljax.core.off_policy import check_replay_counts, normalize_batch
from rljax.core.rollout import EnvRunner, draw_env_randomness, init_runner, mean_completed, step_envs_drawn
from rljax.core.policies import epsilon_greedy_from_noise, exploration_noise, q_network_action
from rljax.core.training import adam, guarded_gradient_step, target_update

LOSSES = ("mse", "huber")


@config_dataclass
class Config(IterationCounts):
    """DQN hyperparameters; defaults are CleanRL's / PureJaxRL's CartPole setting, except a
    smaller step (1e-4, theirs 2.5e-4) on twice their batch (256, theirs 128): with theirs, 4
    of 32 seeds ended under 400 on CartPole (results/robustness.json of 2026-12-18); chosen on
    seed keys 7, 8, 9 and 11 (results/probes/sweeps/README.md). `REFERENCE_DEFAULTS` holds their
    values, which the speed comparisons with PureJaxRL use.

    Counts (`total_timesteps`, `learning_starts`, `train_frequency`, `target_update_interval`,
    `epsilon_decay_steps`) are environment steps summed over all `num_envs` environments.
    """

    ALGORITHM = "DQN"
    ACTION_SPACES = ("Discrete",)  # argmax over a finite set of actions
    OBSERVATION_SPACES = ("Box",)  # images [H, W, C] through the CNN torso, others flattened

    env_id: str = static("CartPole-v1", "environment id for rljax.make")
    total_timesteps: int = static(
        500_000, "env steps in the run, all envs (rounded down to whole iterations)", POSITIVE_INT
    )
    num_envs: int = static(10, "environments stepped together", POSITIVE_INT)
    buffer_size: int = static(10_000, "replay capacity in transitions", POSITIVE_INT)
    batch_size: int = static(
        256, "transitions per gradient step, sampled uniformly with replacement", POSITIVE_INT
    )
    learning_starts: int = static(10_000, "no gradient step until more env steps than this")
    train_frequency: int = static(
        10, "env steps (all envs) per gradient step; a multiple of num_envs", POSITIVE_INT
    )
    target_update_interval: int = static(
        500, "env steps between target updates; a multiple of train_frequency", POSITIVE_INT
    )
    gradient_steps: int = static(
        1, "gradient steps per iteration (every train_frequency env steps), each on a fresh batch",
        POSITIVE_INT,
    )
    hidden_sizes: tuple[int, ...] = static((120, 84), "Q-network hidden layer sizes (ReLU)", HIDDEN_SIZES)
    double_dqn: bool = static(False, "Double DQN: online argmax, target evaluation", BOOL)
    n_step: int = static(
        1, "n-step returns: up to n rewards, then gamma^k Q at the k-th next obs (1: one-step TD)",
        POSITIVE_INT,
    )
    loss: str = static("mse", "TD loss: 'mse' or 'huber' (delta 1)", LOSSES)
    learning_rate: float = leaf(1e-4, "Adam step size (initial value when annealed)", POSITIVE)
    anneal_lr: bool = static(
        False, "decay the step size linearly to 0 over the run's gradient steps", BOOL
    )
    max_grad_norm: float = static(
        0.0, "clip each gradient to this global norm (SB3 uses 10); 0 leaves it unclipped",
        python_number(0, inclusive=True, note="0: no clipping"),
    )
    gamma: float = leaf(0.99, "discount factor in [0, 1]", UNIT_INTERVAL)
    tau: float = leaf(1.0, "target update step: 1 copies, < 1 is Polyak averaging", HALF_OPEN_UNIT)
    epsilon_start: float = leaf(1.0, "exploration epsilon at step 0, in [0, 1]", UNIT_INTERVAL)
    epsilon_end: float = leaf(0.05, "exploration epsilon after the decay, in [0, 1]", UNIT_INTERVAL)
    epsilon_decay_steps: int = leaf(
        250_000, "env steps over which epsilon goes linearly from start to end", POSITIVE
    )
    normalize_observations: bool = static(False, normalize.OBSERVATIONS_DOC, BOOL)
    normalize_rewards: bool = static(False, normalize.REWARDS_DOC, BOOL)

    def __post_init__(self) -> None:
        check_env_id(self)
        check_replay_counts(self)
        if self.target_update_interval % self.train_frequency:
            raise ValueError(
                f"Config.target_update_interval = {self.target_update_interval} is invalid: must "
                f"be a multiple of train_frequency = {self.train_frequency}"
            )

    @property
    def steps_per_iteration(self) -> int:
        """Env steps per iteration, all envs: `train_frequency`."""
        return self.train_frequency

    @property
    def vector_steps_per_iteration(self) -> int:
        """Vectorised steps of the N envs per iteration."""
        return self.train_frequency // self.num_envs

    @property
    def num_gradient_steps(self) -> int:
        """Gradient steps in a full run: gradient_steps in every iteration i (1-based) whose
        env steps i x train_frequency exceed learning_starts."""
        learning_iterations = self.num_iterations - self.learning_starts // self.train_frequency
        return max(learning_iterations, 0) * self.gradient_steps


REFERENCE_DEFAULTS = dict(learning_rate=2.5e-4, batch_size=128)
"""CleanRL's (`dqn_jax.py`) and PureJaxRL's (`dqn.py`) CartPole values of the fields where
rljax's defaults depart from them: `Config(**REFERENCE_DEFAULTS)` is their configuration."""

@flax.struct.dataclass
class TrainState:
    """Everything a run needs to continue bit-identically."""

    params: Any  # online Q-network parameters
    target_params: Any  # target Q-network parameters
    opt_state: Any  # Adam state
    runner: EnvRunner  # env states, current observations [N, ...], episode trackers
    buffer: replay.ReplayBuffer  # replay storage of `replay.Experience`, leaves [buffer_size, ...]
    rng: jax.Array  # key for the iterations still to come
    iteration: jax.Array  # int32[]: iterations done so far
    gradient_steps: jax.Array  # int32[]: gradient steps done so far (including discarded ones)
    diverged: jax.Array  # bool[]: a non-finite loss/grad/param was seen; updates stopped
    last_return: jax.Array  # float[]: mean return of the last iteration in which episodes ended
    last_length: jax.Array  # float[]: likewise, length
    normalizer: normalize.Normalizer  # running obs/return statistics (None where off)


def make_network(config: Config, num_actions: int, obs_ndim: int = 1) -> QNetwork:
    """The Q-network: obs [..., *obs_shape] (`obs_ndim` axes) -> Q [..., num_actions]."""
    return QNetwork(
        num_actions=num_actions, hidden_sizes=tuple(config.hidden_sizes), obs_ndim=obs_ndim
    )


class Parts(NamedTuple):
    """The fixed, non-pytree pieces a config builds: env, Q-network, optimizer."""

    env: Any
    env_params: Any
    network: QNetwork
    optimizer: optax.GradientTransformation


def make_parts(config: Config) -> Parts:
    """The env, the Q-network for its action count and observation shape, the optimizer."""
    env, env_params = make(config.env_id)
    obs_ndim = len(env.observation_space(env_params).shape)
    network = make_network(config, env.action_space(env_params).n, obs_ndim)
    return Parts(env, env_params, network, make_optimizer(config))


def make_optimizer(config: Config) -> optax.GradientTransformation:
    """Adam after the global-norm clip if one is set, its step size decayed linearly to 0 over
    the run's gradient steps with `anneal_lr` (`rljax.core.training.adam`)."""
    return adam(config.learning_rate, config.max_grad_norm,
                max(config.num_gradient_steps, 1) if config.anneal_lr else None)


def epsilon_at(config: Config, env_steps: jax.Array) -> jax.Array:
    """epsilon float[] after `env_steps` steps: linear from start to end, then flat."""
    # Multiplying by the reciprocal, not dividing: XLA turns a division by a constant into
    # exactly this, so a config closed over as constants and one passed as traced leaves give
    # bitwise the same epsilon (and so the same actions).
    dtype = jnp.result_type(float)
    rate = 1.0 / jnp.asarray(config.epsilon_decay_steps, dtype)
    fraction = jnp.minimum(jnp.asarray(env_steps, dtype) * rate, 1.0)
    return config.epsilon_start + (config.epsilon_end - config.epsilon_start) * fraction


def td_target(
    reward: jax.Array,
    terminated: jax.Array,
    next_q_target: jax.Array,
    gamma: jax.Array,
    next_q_online: jax.Array | None = None,
) -> jax.Array:
    """y = r + gamma * (1 - terminated) * Q_target(s', a*), float[B].

    a* = argmax_a Q_target(s', a), or with `next_q_online` (Double DQN) argmax_a Q_online(s', a).
    `next_q_*` are [B, A] at the real next observation s' (the final observation at a truncation,
    which therefore bootstraps; a termination does not).
    """
    if next_q_online is None:
        next_value = jnp.max(next_q_target, axis=-1)
    else:
        best = jnp.argmax(next_q_online, axis=-1)
        next_value = jnp.take_along_axis(next_q_target, best[:, None], axis=-1)[:, 0]
    not_done = 1.0 - terminated.astype(next_value.dtype)
    return reward + gamma * not_done * next_value


def td_loss(
    params: Any,
    target_params: Any,
    batch: replay.Experience | replay.NStepExperience,
    network: QNetwork,
    config: Config,
) -> tuple[jax.Array, jax.Array]:
    """(loss float[], mean Q(s, a) float[]) on a batch [B]; targets carry no gradient.

    mse: mean (Q(s, a) - y)^2 (CleanRL/PureJaxRL); huber: mean of optax.huber_loss, delta 1.
    An `NStepExperience` batch has y = reward + discount * Q_target(s', a*) (its discount is
    gamma^k, 0 after a termination).
    """
    next_q_target = network.apply(target_params, batch.next_obs)
    next_q_online = network.apply(params, batch.next_obs) if config.double_dqn else None
    if isinstance(batch, replay.NStepExperience):  # a termination is already in the discount
        terminated, discount = jnp.zeros(batch.reward.shape, bool), batch.discount
    else:
        terminated, discount = batch.terminated, config.gamma
    target = jax.lax.stop_gradient(
        td_target(batch.reward, terminated, next_q_target, discount, next_q_online)
    )
    q_values = network.apply(params, batch.obs)
    chosen = jnp.take_along_axis(q_values, batch.action[:, None].astype(jnp.int32), axis=-1)[:, 0]
    if config.loss == "huber":
        loss = jnp.mean(optax.huber_loss(chosen, target, delta=1.0))
    else:
        loss = jnp.mean(jnp.square(chosen - target))
    return loss, jnp.mean(chosen)


def init(rng: jax.Array, config: Config) -> TrainState:
    """A fresh run: network and target (equal), Adam state, reset envs, an empty buffer."""
    parts = make_parts(config)
    param_key, env_key, rng = jax.random.split(rng, 3)
    obs_shape = parts.env.observation_space(parts.env_params).shape
    params = parts.network.init(param_key, jnp.zeros(obs_shape, jnp.result_type(float)))
    runner = init_runner(env_key, parts.env, parts.env_params, config.num_envs)
    example = replay.Experience(
        obs=runner.obs[0],
        action=jnp.zeros((), jnp.int32),
        reward=jnp.zeros((), jnp.result_type(float)),
        terminated=jnp.zeros((), bool),
        next_obs=runner.obs[0],
        done=jnp.zeros((), bool) if config.n_step > 1 else None,
    )
    return TrainState(
        params=params,
        target_params=params,
        opt_state=parts.optimizer.init(params),
        runner=runner,
        buffer=replay.init(example, config.buffer_size),
        rng=rng,
        gradient_steps=jnp.zeros((), jnp.int32),
        normalizer=normalize.init(config.normalize_observations, config.normalize_rewards,
                                  obs_shape, config.num_envs),
        **algorithm.bookkeeping(),
    )


class IterationNoise(NamedTuple):
    """One iteration's random numbers, drawn ahead (`draw_noise`); V = vector steps, N = envs."""

    rng: jax.Array  # the run's key after this iteration
    explore: jax.Array  # float[V, N]: a step explores where this is below epsilon
    random_action: jax.Array  # int32[V, N]: the action it then takes
    env_keys: jax.Array  # key[V, N]: the envs' step keys
    resets: Any  # the envs' auto-reset (obs, state), leaves [V, N, ...] (None: drawn in step)
    sample_bits: jax.Array  # uint32[G, B]: random words of the G gradient steps' batches


def draw_noise(state: TrainState, count: int, config: Config, parts: Parts) -> IterationNoise:
    """The random numbers of the next `count` iterations from `state.rng`, leaves [count, ...].

    Each iteration splits the run key into (next key, collect key, sample key) as one
    iteration at a time would; everything drawn from the collect and sample keys is then
    drawn for all `count` iterations at once.
    """

    def advance(rng, _):
        rng, collect_key, sample_key = jax.random.split(rng, 3)
        return rng, (rng, collect_key, sample_key)

    env, env_params = parts.env, parts.env_params
    _, (rngs, collect_keys, sample_keys) = jax.lax.scan(advance, state.rng, None, length=count)
    num_vector_steps, num_envs = config.vector_steps_per_iteration, config.num_envs
    step_keys = jax.vmap(lambda k: jax.random.split(k, num_vector_steps))(collect_keys)  # [K, V]
    act_keys, env_keys = jax.vmap(jax.vmap(jax.random.split, out_axes=1), out_axes=1)(step_keys)
    num_actions = env.action_space(env_params).n
    explore, random_action = jax.vmap(jax.vmap(
        lambda k: exploration_noise(k, (num_envs,), num_actions)))(act_keys)
    env_keys = jax.vmap(jax.vmap(lambda k: jax.random.split(k, num_envs)))(env_keys)  # [K, V, N]
    env_keys, resets = draw_env_randomness(env_keys, env, env_params)
    sample_bits = jax.vmap(
        lambda k: replay.batches_bits(k, config.batch_size, config.gradient_steps))(sample_keys)
    return IterationNoise(rngs, explore, random_action, env_keys, resets, sample_bits)


def iterate(state: TrainState, config: Config, parts: Parts, noise: IterationNoise | None = None):
    """One iteration: act and store `vector_steps_per_iteration` steps, then maybe learn.

    `noise` is this iteration's random numbers (`draw_noise`, which `run` draws ahead in blocks);
    None draws them here. Returns the new state and this iteration's scalar metrics.
    """
    if noise is None:
        noise = jax.tree.map(lambda x: x[0], draw_noise(state, 1, config, parts))
    env, env_params, network = parts.env, parts.env_params, parts.network
    steps_before = state.iteration * config.steps_per_iteration
    normalizer = state.normalizer  # frozen for the iteration (rljax.core.normalize)

    def env_step(runner: EnvRunner, inputs):
        explore, random_action, step_keys, resets, index = inputs
        epsilon = epsilon_at(config, steps_before + index * config.num_envs)
        q_values = network.apply(state.params, normalize.observations(normalizer, runner.obs))
        action = epsilon_greedy_from_noise(q_values, epsilon, explore, random_action)
        runner, transition, completed = step_envs_drawn(
            step_keys, resets, runner, action, env, env_params
        )
        experience = replay.experience_from_transition(transition, keep_done=config.n_step > 1)
        return runner, (experience, completed)

    num_vector_steps = config.vector_steps_per_iteration
    runner, (experience, completed) = jax.lax.scan(
        env_step,
        state.runner,
        (noise.explore, noise.random_action, noise.env_keys, noise.resets,
         jnp.arange(num_vector_steps)),
    )
    next_normalizer = normalize.update(normalizer, experience.obs, experience.reward,
                                       completed.done, config.gamma)
    # [K, N, ...] -> [K * N, ...], step-major: the order the steps happened in.
    experience = jax.tree.map(lambda x: x.reshape((-1, *x.shape[2:])), experience)
    buffer = replay.add(state.buffer, experience)
    env_steps = (state.iteration + 1) * config.steps_per_iteration
    learn = env_steps > config.learning_starts

    optimizer = parts.optimizer
    dtype = jnp.result_type(float)

    def one_gradient_step(carry, batch_bits):
        params, opt_state, diverged = carry
        batch = replay.sample_from_bits(buffer, batch_bits, config.n_step, config.num_envs, config.gamma)
        batch = normalize_batch(normalizer, batch)  # raw in the buffer, frozen statistics
        params, opt_state, diverged, loss, q_mean = guarded_gradient_step(
            td_loss, optimizer, params, opt_state, diverged, state.target_params, batch, network, config
        )
        return (params, opt_state, diverged), (loss.astype(dtype), q_mean.astype(dtype))

    def gradient_step(operand):
        if config.gradient_steps == 1:  # the one-step program has no inner scan
            carry, (loss, q_mean) = one_gradient_step(operand, noise.sample_bits[0])
        else:  # several steps on fresh batches, all against this iteration's target network
            carry, (losses, q_means) = jax.lax.scan(one_gradient_step, operand, noise.sample_bits)
            loss, q_mean = losses.mean(), q_means.mean()
        return (*carry, loss, q_mean)

    def no_step(operand):
        params, opt_state, diverged = operand
        return params, opt_state, diverged, jnp.zeros((), dtype), jnp.zeros((), dtype)

    params, opt_state, diverged, loss, q_mean = jax.lax.cond(
        learn, gradient_step, no_step, (state.params, state.opt_state, state.diverged)
    )
    update_target = jnp.logical_and(learn, env_steps % config.target_update_interval == 0)
    target_params = target_update(update_target, params, state.target_params, config.tau)
    episode_return, episode_length = mean_completed(completed, state.last_return, state.last_length)
    new_state = state.replace(
        params=params, target_params=target_params, opt_state=opt_state, runner=runner,
        buffer=buffer, rng=noise.rng, iteration=state.iteration + 1,
        gradient_steps=state.gradient_steps + learn.astype(jnp.int32) * config.gradient_steps,
        diverged=diverged, last_return=episode_return, last_length=episode_length,
        normalizer=next_normalizer,
    )
    metrics = {
        "env_steps": env_steps,
        "episode_return": episode_return,
        "episode_length": episode_length,
        "q_loss": loss,
        "q_mean": q_mean,
        "epsilon": jnp.asarray(epsilon_at(config, steps_before), dtype),
        "diverged": diverged,
    }
    return new_state, metrics


def run(state: TrainState, config: Config, num_iterations: int,
        progress: Callable[[dict[str, jax.Array]], Any] | None = None) -> tuple[TrainState, dict]:
    """`num_iterations` iterations as one `lax.scan`; metrics have leading axis [num_iterations].

    q_loss and q_mean are 0 in iterations without a gradient step (before learning_starts); with
    `gradient_steps` > 1 they are the means over the iteration's gradient steps.
    """
    return algorithm.run_iterations(
        iterate, make_parts(config), state, config, num_iterations, progress, draw=draw_noise
    )


def train(
    rng: jax.Array, config: Config, progress: Callable[[dict[str, jax.Array]], Any] | None = None
) -> tuple[TrainState, dict[str, jax.Array]]:
    """A whole run: `run(init(rng, config), config, config.num_iterations, progress)`."""
    return algorithm.train(init, run, rng, config, progress)


def act(config: Config, state: TrainState, obs: jax.Array, key: jax.Array, greedy: bool = True,
        epsilon: float | jax.Array | None = None) -> jax.Array:
    """Actions int32[N] for observations [N, ...]: argmax Q, or epsilon-greedy.

    Not greedy: epsilon-greedy with `epsilon` (default `config.epsilon_end`). The Q-network
    sees `obs` standardised by the state's frozen statistics (`normalize_observations`).
    """
    q_values = make_parts(config).network.apply(state.params, normalize.observations(state.normalizer, obs))
    return q_network_action(q_values, key, greedy, config.epsilon_end if epsilon is None else epsilon)


def evaluate(key: jax.Array, config: Config, state: TrainState, num_episodes: int = 100,
             greedy: bool = True, epsilon: float | jax.Array | None = None) -> jax.Array:
    """Undiscounted returns float[num_episodes] of the online Q-network's policy.

    greedy: argmax Q. Otherwise epsilon-greedy with `epsilon` (default `config.epsilon_end`).
    """
    return algorithm.evaluate(act, make_parts(config), key, config, state, num_episodes,
                              greedy=greedy, epsilon=epsilon)


PRESETS = presets.for_algorithm("dqn")
"""Tuned Configs per environment (`tuned`), from `rljax.algos.presets`."""


def tuned(env_id: str, **overrides: Any) -> Config:
    """The Config tuned for `env_id` (PRESETS), with `overrides` applied to its fields.

    ValueError if `env_id` has no preset (the message lists those that have one).
    """
    return presets.tuned(Config, "dqn", env_id, overrides)
