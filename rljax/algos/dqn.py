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
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import optax

from rljax.envs import make
from rljax.core import replay
from rljax.algos.registry import check_env_id
from rljax.core.config import (
    Preset,
    tuned_config,
    check,
    check_bool,
    check_choice,
    check_hidden_sizes,
    check_positive_int,
    config_dataclass,
    leaf,
    static,
)
from rljax.core.evaluate import episode_returns
from rljax.core.networks import QNetwork
from rljax.core.rollout import EnvRunner, draw_env_randomness, init_runner, mean_completed, step_envs_drawn
from rljax.core.training import guarded_update, scan_iterations, sum_is_finite

LOSSES = ("mse", "huber")


@config_dataclass
class Config:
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
    OBSERVATION_SPACES = ("Box",)  # any shape: flattened for the MLP

    env_id: str = static("CartPole-v1", "environment id for rljax.make")
    total_timesteps: int = static(
        500_000, "env steps in the run, all envs (rounded down to whole iterations)"
    )
    num_envs: int = static(10, "environments stepped together")
    buffer_size: int = static(10_000, "replay capacity in transitions")
    batch_size: int = static(
        256, "transitions per gradient step, sampled uniformly with replacement"
    )
    learning_starts: int = static(10_000, "no gradient step until more env steps than this")
    train_frequency: int = static(
        10, "env steps (all envs) per gradient step; a multiple of num_envs"
    )
    target_update_interval: int = static(
        500, "env steps between target updates; a multiple of train_frequency"
    )
    gradient_steps: int = static(
        1, "gradient steps per iteration (every train_frequency env steps), each on a fresh batch"
    )
    hidden_sizes: tuple[int, ...] = static((120, 84), "Q-network hidden layer sizes (ReLU)")
    double_dqn: bool = static(False, "Double DQN: online argmax, target evaluation")
    n_step: int = static(
        1, "n-step returns: up to n rewards, then gamma^k Q at the k-th next obs (1: one-step TD)"
    )
    loss: str = static("mse", "TD loss: 'mse' or 'huber' (delta 1)")
    learning_rate: float = leaf(1e-4, "Adam step size (initial value when annealed)")
    anneal_lr: bool = static(
        False, "decay the step size linearly to 0 over the run's gradient steps"
    )
    max_grad_norm: float = static(
        0.0, "clip each gradient to this global norm (SB3 uses 10); 0 leaves it unclipped"
    )
    gamma: float = leaf(0.99, "discount factor in [0, 1]")
    tau: float = leaf(1.0, "target update step: 1 copies, < 1 is Polyak averaging")
    epsilon_start: float = leaf(1.0, "exploration epsilon at step 0, in [0, 1]")
    epsilon_end: float = leaf(0.05, "exploration epsilon after the decay, in [0, 1]")
    epsilon_decay_steps: int = leaf(
        250_000, "env steps over which epsilon goes linearly from start to end"
    )

    def __post_init__(self) -> None:
        check_env_id(self)
        check_positive_int(
            self,
            "total_timesteps",
            "num_envs",
            "buffer_size",
            "batch_size",
            "train_frequency",
            "target_update_interval",
            "gradient_steps",
            "n_step",
        )
        if (
            isinstance(self.learning_starts, bool)
            or not isinstance(self.learning_starts, int)
            or not 0 <= self.learning_starts <= self.total_timesteps
        ):
            raise ValueError(
                f"Config.learning_starts = {self.learning_starts!r} is invalid: "
                f"must be an integer in [0, total_timesteps = {self.total_timesteps}]"
            )
        if self.buffer_size < self.batch_size:
            raise ValueError(
                f"Config.buffer_size = {self.buffer_size} is invalid: "
                f"must be >= batch_size = {self.batch_size}"
            )
        if self.buffer_size < self.num_envs:
            raise ValueError(
                f"Config.buffer_size = {self.buffer_size} is invalid: "
                f"must be >= num_envs = {self.num_envs} (one vectorised step must fit)"
            )
        if self.train_frequency % self.num_envs:
            raise ValueError(
                f"Config.train_frequency = {self.train_frequency} is invalid: must be a multiple "
                f"of num_envs = {self.num_envs} (whole vectorised steps per gradient step)"
            )
        if self.target_update_interval % self.train_frequency:
            raise ValueError(
                f"Config.target_update_interval = {self.target_update_interval} is invalid: must "
                f"be a multiple of train_frequency = {self.train_frequency}"
            )
        if self.total_timesteps < self.train_frequency:
            raise ValueError(
                f"Config.total_timesteps = {self.total_timesteps} is invalid: must be >= "
                f"train_frequency = {self.train_frequency} (at least one iteration)"
            )
        check_hidden_sizes(self, "hidden_sizes")
        check_bool(self, "double_dqn", "anneal_lr")
        check_choice(self, "loss", LOSSES)
        check(self, "learning_rate", lambda v: v > 0, "must be > 0")
        if isinstance(self.max_grad_norm, bool) or not (
            isinstance(self.max_grad_norm, (int, float)) and self.max_grad_norm >= 0
        ):
            raise ValueError(
                f"Config.max_grad_norm = {self.max_grad_norm!r} is invalid: must be a number >= 0 "
                "(0: no clipping)"
            )
        check(self, "gamma", lambda v: (v >= 0) & (v <= 1), "must be in [0, 1]")
        check(self, "tau", lambda v: (v > 0) & (v <= 1), "must be in (0, 1]")
        check(self, "epsilon_start", lambda v: (v >= 0) & (v <= 1), "must be in [0, 1]")
        check(self, "epsilon_end", lambda v: (v >= 0) & (v <= 1), "must be in [0, 1]")
        check(self, "epsilon_decay_steps", lambda v: v > 0, "must be > 0")

    @property
    def steps_per_iteration(self) -> int:
        """Env steps per iteration, all envs: `train_frequency`."""
        return self.train_frequency

    @property
    def vector_steps_per_iteration(self) -> int:
        """Vectorised steps of the N envs per iteration."""
        return self.train_frequency // self.num_envs

    @property
    def num_iterations(self) -> int:
        """Iterations in a full run: total_timesteps // train_frequency."""
        return self.total_timesteps // self.train_frequency

    @property
    def num_gradient_steps(self) -> int:
        """Gradient steps in a full run: gradient_steps in every iteration i (1-based) whose
        env steps i x train_frequency exceed learning_starts."""
        learning_iterations = self.num_iterations - self.learning_starts // self.train_frequency
        return max(learning_iterations, 0) * self.gradient_steps


ZOO_DQN = "rl-baselines3-zoo hyperparams/dqn.yml"

REFERENCE_DEFAULTS = dict(learning_rate=2.5e-4, batch_size=128)
"""CleanRL's (`dqn_jax.py`) and PureJaxRL's (`dqn.py`) CartPole values of the fields where
rljax's defaults depart from them: `Config(**REFERENCE_DEFAULTS)` is their configuration."""

PRESETS: dict[str, Preset] = {
    "CartPole-v1": Preset(
        dict(total_timesteps=50_000, num_envs=4, learning_rate=2.3e-3, batch_size=64,
             buffer_size=100_000, learning_starts=1_000, gamma=0.99, train_frequency=256,
             gradient_steps=128, target_update_interval=256, epsilon_decay_steps=8_000,
             epsilon_end=0.04, hidden_sizes=(256, 256), loss="huber", max_grad_norm=10.0,
             n_step=5, anneal_lr=True),
        f"{ZOO_DQN} CartPole-v1 (its target sync every 10 steps is, between training phases, "
        "a sync before each phase; Huber loss and grad norm 10 are SB3's DQN defaults), with "
        "5-step returns, which a sweep on other seeds chose (results/probes/sweeps/dqn_cp_nstep, key "
        "7: 5 steps 500.0 on 8 of 8, 3 steps 374.2, the zoo's one step 345.0), and the step "
        "size decayed linearly to 0, chosen over 24 seeds of keys 7, 9 and 11 "
        "(results/probes/sweeps/dqn_cp_nstep_anneal*: mean 497.2, lowest seed 449.0; constant 2.3e-3: "
        "481.8, lowest 274.7; lr 1e-3 constant / decayed: 480.8 / 485.3)",
    ),
    "Acrobot-v1": Preset(
        dict(total_timesteps=100_000, num_envs=4, learning_rate=6.3e-4, batch_size=128,
             buffer_size=50_000, learning_starts=0, gamma=0.99, train_frequency=4,
             gradient_steps=4, target_update_interval=248, epsilon_decay_steps=12_000,
             epsilon_end=0.1, hidden_sizes=(128, 128), loss="huber", max_grad_norm=10.0),
        f"{ZOO_DQN} Acrobot-v1 with a 128-128 Q-network instead of 256-256, a quarter of the "
        "compute (8 other seeds: -76.8; 64-64: -81.7), and target interval 248, the multiple of "
        "train_frequency nearest its 250",
    ),
    "MountainCar-v0": Preset(
        dict(total_timesteps=120_000, num_envs=4, learning_rate=4e-3, batch_size=128,
             buffer_size=10_000, learning_starts=1_000, gamma=0.98, train_frequency=16,
             gradient_steps=8, target_update_interval=608, epsilon_decay_steps=24_000,
             epsilon_end=0.07, hidden_sizes=(128, 128), loss="huber", max_grad_norm=10.0,
             n_step=3),
        f"{ZOO_DQN} MountainCar-v0 with a 128-128 Q-network instead of 256-256 (8 other seeds: "
        "-115.9; 64-64: -137.4), target interval 608, the multiple of train_frequency "
        "nearest its 600, and 3-step returns, which a sweep on other seeds chose "
        "(results/probes/sweeps/dqn_mc_nstep: -111.3 on 16 seeds, against one-step's -122.1 and "
        "5-step's -142.2)",
    ),
}
"""Tuned Configs per environment (`tuned`); each says where its values come from."""


def tuned(env_id: str, **overrides: Any) -> Config:
    """The Config tuned for `env_id` (PRESETS), with `overrides` applied to its fields.

    ValueError if `env_id` has no preset (the message lists those that have one).
    """
    return tuned_config(Config, PRESETS, env_id, overrides)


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
    episode_return: jax.Array  # float[]: mean return of the last iteration in which episodes ended
    episode_length: jax.Array  # float[]: likewise, length


def make_network(config: Config, num_actions: int, obs_ndim: int = 1) -> QNetwork:
    """The Q-network: obs [..., *obs_shape] (`obs_ndim` axes) -> Q [..., num_actions]."""
    return QNetwork(
        num_actions=num_actions, hidden_sizes=tuple(config.hidden_sizes), obs_ndim=obs_ndim
    )


def _network_for(config: Config, env: Any, env_params: Any) -> QNetwork:
    """The Q-network for the env's action count and observation shape."""
    obs_ndim = len(env.observation_space(env_params).shape)
    return make_network(config, env.action_space(env_params).n, obs_ndim)


def make_optimizer(config: Config) -> optax.GradientTransformation:
    """Adam with the (possibly traced) learning rate, after the global-norm clip if one is set.

    With `anneal_lr` the rate after k gradient steps is learning_rate x max(0, 1 - k / K),
    K = `config.num_gradient_steps` (PureJaxRL's LR_LINEAR_DECAY, counted in gradient steps).
    """
    learning_rate = config.learning_rate
    if config.anneal_lr:
        total = max(config.num_gradient_steps, 1)

        def learning_rate(count):
            return config.learning_rate * jnp.maximum(0.0, 1.0 - count / total)

    adam = optax.adam(learning_rate)
    if config.max_grad_norm > 0:
        return optax.chain(optax.clip_by_global_norm(config.max_grad_norm), adam)
    return adam


def epsilon_at(config: Config, env_steps: jax.Array) -> jax.Array:
    """epsilon float[] after `env_steps` steps: linear from start to end, then flat."""
    # Multiplying by the reciprocal, not dividing: XLA turns a division by a constant into
    # exactly this, so a config closed over as constants and one passed as traced leaves give
    # bitwise the same epsilon (and so the same actions).
    dtype = jnp.result_type(float)
    rate = 1.0 / jnp.asarray(config.epsilon_decay_steps, dtype)
    fraction = jnp.minimum(jnp.asarray(env_steps, dtype) * rate, 1.0)
    return config.epsilon_start + (config.epsilon_end - config.epsilon_start) * fraction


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
    greedy = jnp.argmax(q_values, axis=-1).astype(jnp.int32)
    return jnp.where(explore < epsilon, random_action, greedy)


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
    env, env_params = make(config.env_id)
    network = _network_for(config, env, env_params)
    param_key, env_key, rng = jax.random.split(rng, 3)
    obs_shape = env.observation_space(env_params).shape
    params = network.init(param_key, jnp.zeros(obs_shape, jnp.result_type(float)))
    runner = init_runner(env_key, env, env_params, config.num_envs)
    example = replay.Experience(
        obs=runner.obs[0],
        action=jnp.zeros((), jnp.int32),
        reward=jnp.zeros((), jnp.result_type(float)),
        terminated=jnp.zeros((), bool),
        next_obs=runner.obs[0],
        done=jnp.zeros((), bool) if config.n_step > 1 else None,
    )
    dtype = jnp.result_type(float)
    return TrainState(
        params=params,
        target_params=params,
        opt_state=make_optimizer(config).init(params),
        runner=runner,
        buffer=replay.init(example, config.buffer_size),
        rng=rng,
        iteration=jnp.zeros((), jnp.int32),
        gradient_steps=jnp.zeros((), jnp.int32),
        diverged=jnp.zeros((), bool),
        episode_return=jnp.zeros((), dtype),
        episode_length=jnp.zeros((), dtype),
    )


class IterationNoise(NamedTuple):
    """One iteration's random numbers, drawn ahead (`draw_noise`); V = vector steps, N = envs."""

    rng: jax.Array  # the run's key after this iteration
    explore: jax.Array  # float[V, N]: a step explores where this is below epsilon
    random_action: jax.Array  # int32[V, N]: the action it then takes
    env_keys: jax.Array  # key[V, N]: the envs' step keys
    resets: Any  # the envs' auto-reset (obs, state), leaves [V, N, ...] (None: drawn in step)
    sample_bits: jax.Array  # uint32[G, B]: random words of the G gradient steps' batches


def draw_noise(state: TrainState, count: int, config: Config, env: Any, env_params: Any) -> IterationNoise:
    """The random numbers of the next `count` iterations from `state.rng`, leaves [count, ...].

    Each iteration splits the run key into (next key, collect key, sample key) as one
    iteration at a time would; everything drawn from the collect and sample keys is then
    drawn for all `count` iterations at once.
    """

    def advance(rng, _):
        rng, collect_key, sample_key = jax.random.split(rng, 3)
        return rng, (rng, collect_key, sample_key)

    _, (rngs, collect_keys, sample_keys) = jax.lax.scan(advance, state.rng, None, length=count)
    num_vector_steps, num_envs = config.vector_steps_per_iteration, config.num_envs
    step_keys = jax.vmap(lambda k: jax.random.split(k, num_vector_steps))(collect_keys)  # [K, V]
    act_keys, env_keys = jax.vmap(jax.vmap(jax.random.split, out_axes=1), out_axes=1)(step_keys)
    num_actions = env.action_space(env_params).n
    explore, random_action = jax.vmap(jax.vmap(
        lambda k: exploration_noise(k, (num_envs,), num_actions)))(act_keys)
    env_keys = jax.vmap(jax.vmap(lambda k: jax.random.split(k, num_envs)))(env_keys)  # [K, V, N]
    env_keys, resets = draw_env_randomness(env_keys, env, env_params)
    if config.gradient_steps == 1:  # the batch is drawn from the sample key itself
        sample_bits = jax.vmap(lambda k: replay.index_bits(k, config.batch_size))(sample_keys)[:, None]
    else:
        sample_bits = jax.vmap(lambda k: jax.vmap(lambda b: replay.index_bits(b, config.batch_size))(
            jax.random.split(k, config.gradient_steps)))(sample_keys)
    return IterationNoise(rngs, explore, random_action, env_keys, resets, sample_bits)


def _iteration(state: TrainState, noise: IterationNoise, config: Config, env: Any, env_params: Any,
               network: QNetwork):
    """One iteration: act and store `vector_steps_per_iteration` steps, then maybe learn."""
    steps_before = state.iteration * config.steps_per_iteration

    def env_step(runner: EnvRunner, inputs):
        explore, random_action, step_keys, resets, index = inputs
        epsilon = epsilon_at(config, steps_before + index * config.num_envs)
        q_values = network.apply(state.params, runner.obs)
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
    # [K, N, ...] -> [K * N, ...], step-major: the order the steps happened in.
    experience = jax.tree.map(lambda x: x.reshape((-1, *x.shape[2:])), experience)
    buffer = replay.add(state.buffer, experience)
    env_steps = (state.iteration + 1) * config.steps_per_iteration
    learn = env_steps > config.learning_starts

    optimizer = make_optimizer(config)
    dtype = jnp.result_type(float)

    def one_gradient_step(carry, batch_bits):
        params, opt_state, diverged = carry
        indices = replay.indices_from_bits(batch_bits, buffer.size)
        if config.n_step == 1:
            batch = replay.sample_at(buffer, indices)
        else:  # the buffer holds num_envs items per vector step, step-major
            batch = replay.n_step_at(buffer, indices, config.n_step, config.num_envs, config.gamma)
        (loss, q_mean), grads = jax.value_and_grad(td_loss, has_aux=True)(
            params, state.target_params, batch, network, config
        )
        updates, new_opt_state = optimizer.update(grads, opt_state, params)
        new_params = optax.apply_updates(params, updates)
        # A finite loss and finite gradients (their sum is finite) with finite params give
        # finite Adam updates, so this check stands for "loss, grads and new params all
        # finite" at less cost than a check of every new leaf.
        finite = jnp.logical_and(jnp.isfinite(loss), sum_is_finite(grads))
        (params, opt_state), diverged = guarded_update(
            diverged, finite, (new_params, new_opt_state), (params, opt_state)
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
    target_params = jax.lax.cond(
        update_target,
        lambda p, t: optax.incremental_update(p, t, config.tau),
        lambda p, t: t,
        params,
        state.target_params,
    )
    episode_return, episode_length = mean_completed(
        completed, state.episode_return, state.episode_length
    )
    new_state = TrainState(
        params=params,
        target_params=target_params,
        opt_state=opt_state,
        runner=runner,
        buffer=buffer,
        rng=noise.rng,
        iteration=state.iteration + 1,
        gradient_steps=state.gradient_steps + learn.astype(jnp.int32) * config.gradient_steps,
        diverged=diverged,
        episode_return=episode_return,
        episode_length=episode_length,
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


def run(
    state: TrainState,
    config: Config,
    num_iterations: int,
    progress: Callable[[dict[str, jax.Array]], Any] | None = None,
) -> tuple[TrainState, dict[str, jax.Array]]:
    """`num_iterations` iterations as one `lax.scan`; metrics have leading axis [num_iterations].

    q_loss and q_mean are 0 in iterations without a gradient step (before learning_starts); with
    `gradient_steps` > 1 they are the means over the iteration's gradient steps.
    """
    env, env_params = make(config.env_id)
    network = _network_for(config, env, env_params)

    return scan_iterations(
        lambda s, noise: _iteration(s, noise, config, env, env_params, network),
        state,
        num_iterations,
        progress,
        draw=lambda s, count: draw_noise(s, count, config, env, env_params),
    )


def train(
    rng: jax.Array,
    config: Config,
    progress: Callable[[dict[str, jax.Array]], Any] | None = None,
) -> tuple[TrainState, dict[str, jax.Array]]:
    """A whole run: `run(init(rng, config), config, config.num_iterations, progress)`."""
    return run(init(rng, config), config, config.num_iterations, progress)


def act(
    config: Config,
    state: TrainState,
    obs: jax.Array,
    key: jax.Array,
    greedy: bool = True,
    epsilon: float | jax.Array | None = None,
) -> jax.Array:
    """Actions int32[N] for observations [N, ...]: argmax Q, or epsilon-greedy.

    Not greedy: epsilon-greedy with `epsilon` (default `config.epsilon_end`).
    """
    env, env_params = make(config.env_id)
    q_values = _network_for(config, env, env_params).apply(state.params, obs)
    if greedy:
        return jnp.argmax(q_values, axis=-1).astype(jnp.int32)
    return epsilon_greedy(key, q_values, config.epsilon_end if epsilon is None else epsilon)


def evaluate(
    key: jax.Array,
    config: Config,
    state: TrainState,
    num_episodes: int = 100,
    greedy: bool = True,
    epsilon: float | jax.Array | None = None,
) -> jax.Array:
    """Undiscounted returns float[num_episodes] of the online Q-network's policy.

    greedy: argmax Q. Otherwise epsilon-greedy with `epsilon` (default `config.epsilon_end`).
    """
    env, env_params = make(config.env_id)
    policy = lambda trained, obs, act_key: act(config, trained, obs, act_key, greedy, epsilon)  # noqa: E731
    return episode_returns(key, policy, state, env, env_params, num_episodes)
