"""PQN (Gallici et al., "Simplifying Deep Temporal Difference Learning", ICLR 2025): online
Q(lambda) over many vectorised environments with a LayerNorm Q-network, no replay buffer and no
target network.

An iteration rolls out `num_envs` environments for `num_steps` steps epsilon-greedily under the
current Q-network, computes Peng's Q(lambda) targets with one reverse scan over the rollout
(`rljax.core.returns.q_lambda_returns`: bootstrapping from max Q at the final observation of a
time-limit cut and at the rollout's end, from 0 at a termination), then regresses Q(s, a) on
them for `update_epochs` shuffled passes of `num_minibatches` RAdam steps.

Follows purejaxql's `purejaxql/pqn_gymnax.py` (commit 47af6d7), whose CartPole config gives the
defaults: epsilon is one value per iteration, linear in the iteration count from epsilon_start
to epsilon_end over the first `epsilon_decay_fraction` of the run's iterations; the targets use
the max Q of the network that acted (the parameters before the iteration's updates); the loss
is 0.5 E[(Q(s, a) - G)^2]; the step size decays linearly to 0 over the run's gradient steps;
gradients are clipped to a global norm before RAdam. With `normalize_observations` /
`normalize_rewards` (`rljax.core.normalize`, off by default) the Q-network sees observations,
and the targets rewards, normalised by the statistics of the iteration's start, as PPO's do; the
iteration's rollout is merged in at its end. One departure: purejaxql's gymnax envs
report a truncation as a termination, so its targets do not bootstrap there; these do.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import optax

from rljax.algos import presets
from rljax.algos.registry import check_env_id
from rljax.core import algorithm, normalize
from rljax.core.config import (
    BOOL,
    HALF_OPEN_UNIT,
    HIDDEN_SIZES,
    POSITIVE,
    POSITIVE_INT,
    UNIT_INTERVAL,
    RolloutCounts,
    check_rollout_counts,
    config_dataclass,
    leaf,
    static,
)
from rljax.core.networks import QNetwork
from rljax.core.policies import epsilon_greedy_from_noise, exploration_noise, q_network_action
from rljax.core.returns import q_lambda_returns
from rljax.core.rollout import EnvRunner, CompletedEpisodes, Transition, init_runner, mean_completed, rollout
from rljax.core.training import all_finite, guarded_update, shuffled_minibatch_epochs, norm_is_finite
from rljax.envs import make


@config_dataclass
class Config(RolloutCounts):
    """PQN hyperparameters; defaults are purejaxql's CartPole setting
    (`purejaxql/config/alg/pqn_cartpole.yaml`, commit 47af6d7)."""

    ALGORITHM = "PQN"
    ACTION_SPACES = ("Discrete",)  # argmax over a finite set of actions
    OBSERVATION_SPACES = ("Box",)  # images [H, W, C] through the CNN torso, others flattened

    env_id: str = static("CartPole-v1", "environment id for rljax.make")
    total_timesteps: int = static(
        500_000, "env steps in the run, all envs (rounded down to whole iterations)", POSITIVE_INT
    )
    num_envs: int = static(32, "environments stepped together", POSITIVE_INT)
    num_steps: int = static(64, "steps per environment per iteration (rollout length)", POSITIVE_INT)
    update_epochs: int = static(4, "shuffled passes over each rollout", POSITIVE_INT)
    num_minibatches: int = static(
        16, "minibatches per epoch; must divide num_envs * num_steps", POSITIVE_INT
    )
    hidden_sizes: tuple[int, ...] = static(
        (256, 256), "Q-network hidden layer sizes (ReLU)", HIDDEN_SIZES
    )
    layer_norm: bool = static(
        True, "LayerNorm after every hidden layer (and the convolution), before the ReLU", BOOL
    )
    batch_norm: bool = static(
        False, "BatchNorm there instead (purejaxql's norm_type batch_norm; needs layer_norm "
        "False): the minibatch's statistics in the gradient steps, the running averages "
        "(momentum 0.99) when acting and in the targets", BOOL,
    )
    anneal_lr: bool = static(
        True, "decay the step size linearly to 0 over the run's gradient steps", BOOL
    )
    learning_rate: float = leaf(1e-4, "RAdam step size (initial value when annealed)", POSITIVE)
    max_grad_norm: float = leaf(10.0, "clip each gradient to this global norm, > 0", POSITIVE)
    gamma: float = leaf(0.99, "discount factor in [0, 1]", UNIT_INTERVAL)
    q_lambda: float = leaf(0.95, "lambda of the Q(lambda) targets, in [0, 1]", UNIT_INTERVAL)
    reward_scale: float = leaf(
        0.1, "rewards are multiplied by this in the targets (metrics see the env's), > 0", POSITIVE
    )
    epsilon_start: float = leaf(1.0, "exploration epsilon at iteration 0, in [0, 1]", UNIT_INTERVAL)
    epsilon_end: float = leaf(0.2, "exploration epsilon after the decay, in [0, 1]", UNIT_INTERVAL)
    epsilon_decay_fraction: float = leaf(
        0.2, "fraction of the run's iterations over which epsilon goes linearly from start to "
        "end, in (0, 1]", HALF_OPEN_UNIT,
    )
    normalize_observations: bool = static(False, normalize.OBSERVATIONS_DOC, BOOL)
    normalize_rewards: bool = static(False, normalize.REWARDS_DOC, BOOL)

    def __post_init__(self) -> None:
        check_env_id(self)
        check_rollout_counts(self, self.num_minibatches)
        if self.layer_norm and self.batch_norm:
            raise ValueError("PQN Config: layer_norm and batch_norm are exclusive (one "
                             "normalisation per layer); set layer_norm=False to use batch_norm=True")

    @property
    def minibatch_size(self) -> int:
        """Transitions per gradient step: num_envs * num_steps / num_minibatches."""
        return self.steps_per_iteration // self.num_minibatches

    @property
    def num_gradient_steps(self) -> int:
        """Gradient steps in a full run: num_iterations * update_epochs * num_minibatches."""
        return self.num_iterations * self.update_epochs * self.num_minibatches


@flax.struct.dataclass
class TrainState:
    """Everything a run needs to continue bit-identically."""

    iteration: jax.Array  # int32[]: iterations done (drives epsilon and env_steps)
    diverged: jax.Array  # bool[]: a non-finite loss, gradient or parameter was seen
    last_return: jax.Array  # float[]: mean return of the latest iteration in which episodes ended
    last_length: jax.Array  # float[]: likewise, length
    params: Any  # Q-network parameters
    opt_state: Any  # gradient clip + RAdam state (its count drives the step-size decay)
    runner: EnvRunner  # env states, current observations [N, ...], episode trackers
    rng: jax.Array  # key for the iterations still to come
    normalizer: normalize.Normalizer  # running obs/return statistics (None where off)


class Batch(NamedTuple):
    """One iteration's regression data, leading axis [B] = [num_steps * num_envs]."""

    obs: jax.Array  # [B, *obs_shape]
    action: jax.Array  # int32[B]
    target: jax.Array  # float[B]: the Q(lambda) target G


class Learner(NamedTuple):
    """The carry of the minibatch steps."""

    params: Any
    opt_state: Any
    finite: jax.Array  # bool[]: every loss and gradient of this iteration so far was finite


def epsilon_at(config: Config, iteration: jax.Array) -> jax.Array:
    """epsilon float[] of iteration `iteration` (0-based, all its steps act with it):

        epsilon_start + (epsilon_end - epsilon_start) min(i / (fraction * num_iterations), 1)

    purejaxql's `optax.linear_schedule(EPS_START, EPS_FINISH, EPS_DECAY * NUM_UPDATES)` at its
    update count.
    """
    dtype = jnp.result_type(float)
    # the reciprocal, so a config closed over as constants and one passed as traced leaves give
    # bitwise the same epsilon (XLA turns a division by a constant into this multiply)
    rate = 1.0 / (jnp.asarray(config.epsilon_decay_fraction, dtype) * config.num_iterations)
    fraction = jnp.minimum(jnp.asarray(iteration, dtype) * rate, 1.0)
    return config.epsilon_start + (config.epsilon_end - config.epsilon_start) * fraction


def q_loss(params: Any, minibatch: Batch, network: QNetwork
           ) -> tuple[jax.Array, tuple[jax.Array, dict]]:
    """(loss float[], (mean Q(s, a) float[], new batch statistics)) on a minibatch [b]:
    0.5 mean (Q(s, a) - G)^2, the targets G fixed (computed before the updates). With
    `batch_norm` the network normalises by the minibatch's statistics and the running averages
    it updates are returned (`{}` without)."""
    if network.batch_norm:
        q_values, new_stats = network.apply(params, minibatch.obs, train=True, mutable=["batch_stats"])
    else:
        q_values, new_stats = network.apply(params, minibatch.obs), {}
    chosen = jnp.take_along_axis(q_values, minibatch.action[:, None], axis=-1)[:, 0]
    return 0.5 * jnp.mean(jnp.square(chosen - minibatch.target)), (jnp.mean(chosen), new_stats)


class Parts(NamedTuple):
    """The fixed, non-pytree pieces a config builds: env, Q-network, optimizer."""

    env: Any
    env_params: Any
    network: QNetwork
    optimizer: optax.GradientTransformation


def make_network(config: Config, num_actions: int, obs_ndim: int = 1) -> QNetwork:
    """The Q-network: obs [..., *obs_shape] (`obs_ndim` axes; [H, W, C] images through the CNN
    torso) -> Q [..., num_actions], LayerNorm'd with `layer_norm`, BatchNorm'd with `batch_norm`."""
    return QNetwork(num_actions=num_actions, hidden_sizes=tuple(config.hidden_sizes),
                    obs_ndim=obs_ndim, layer_norm=config.layer_norm, batch_norm=config.batch_norm)


def learning_rate_at(config: Config, gradient_steps: jax.Array) -> jax.Array:
    """The step size float[] after `gradient_steps` steps: learning_rate (1 - k / K), K the run's
    gradient steps, with `anneal_lr` (purejaxql's linear schedule to 1e-20); else constant."""
    rate = jnp.asarray(config.learning_rate, jnp.result_type(float))
    if not config.anneal_lr:
        return rate
    return rate * jnp.maximum(0.0, 1.0 - gradient_steps / config.num_gradient_steps)


def make_optimizer(config: Config) -> optax.GradientTransformation:
    """The global-norm clip, then RAdam (optax defaults) at `learning_rate_at` its step count."""
    return optax.chain(
        optax.clip_by_global_norm(config.max_grad_norm),
        optax.radam(lambda count: learning_rate_at(config, count)),
    )


def make_parts(config: Config) -> Parts:
    """The env, the Q-network for its action count and observation shape, the optimizer."""
    env, env_params = make(config.env_id)
    obs_ndim = len(env.observation_space(env_params).shape)
    network = make_network(config, env.action_space(env_params).n, obs_ndim)
    return Parts(env, env_params, network, make_optimizer(config))


def init(rng: jax.Array, config: Config) -> TrainState:
    """A fresh run: Q-network, optimizer state, reset environments."""
    parts = make_parts(config)
    param_key, env_key, rng = jax.random.split(rng, 3)
    obs_shape = parts.env.observation_space(parts.env_params).shape
    params = parts.network.init(param_key, jnp.zeros(obs_shape, jnp.result_type(float)))
    return TrainState(
        **algorithm.bookkeeping(),
        params=params,
        opt_state=parts.optimizer.init(params),
        runner=init_runner(env_key, parts.env, parts.env_params, config.num_envs),
        rng=rng,
        normalizer=normalize.init(config.normalize_observations, config.normalize_rewards,
                                  obs_shape, config.num_envs),
    )


def collect(
    key: jax.Array, params: Any, runner: EnvRunner, epsilon: jax.Array, config: Config, parts: Parts,
    normalizer: normalize.Normalizer = normalize.OFF,
) -> tuple[EnvRunner, Transition, CompletedEpisodes, jax.Array]:
    """Roll out epsilon-greedy actions and compute the Q(lambda) targets.

    Returns (runner, transitions [T, N], completed episodes [T, N], targets float[T, N]).
    max Q at every step's next observation is one batched pass over all T·N final observations
    with the parameters that acted, so a truncated step bootstraps from max Q(final observation).
    The Q-network sees observations normalised by `normalizer`, and the targets its scaled
    rewards (times `reward_scale`); the transitions keep the env's observations and rewards.
    """
    network = parts.network
    num_actions = parts.env.action_space(parts.env_params).n

    def policy_noise(step_key):  # drawn for all steps before the rollout's scan
        return exploration_noise(step_key, (config.num_envs,), num_actions)

    def policy(params, obs, noise):
        explore, random_action = noise
        q_values = network.apply(params, normalize.observations(normalizer, obs))
        action = epsilon_greedy_from_noise(q_values, epsilon, explore, random_action)
        return action, None

    runner, transitions, completed = rollout(
        key, runner, policy, params, parts.env, parts.env_params, config.num_steps,
        policy_noise=policy_noise,
    )
    next_obs = normalize.observations(normalizer, transitions.next_obs)
    next_max_q = jnp.max(network.apply(params, next_obs), axis=-1)
    rewards = normalize.rewards(normalizer, transitions.reward)
    rewards = rewards * jnp.asarray(config.reward_scale, rewards.dtype)
    targets = q_lambda_returns(rewards, transitions.terminated, transitions.truncated, next_max_q,
                               config.gamma, config.q_lambda)
    return runner, transitions, completed, targets


def update(key: jax.Array, learner: Learner, batch: Batch, config: Config, parts: Parts
           ) -> tuple[Learner, jax.Array, jax.Array]:
    """`update_epochs` shuffled passes of `num_minibatches` RAdam steps on `q_loss`.

    Returns the learner (`finite` False if any loss or gradient was non-finite), and the loss
    and mean Q(s, a) averaged over all the steps (each float[]).
    """

    def minibatch_step(learner: Learner, minibatch: Batch):
        (loss, (q_mean, new_stats)), grads = jax.value_and_grad(q_loss, has_aux=True)(
            learner.params, minibatch, parts.network
        )
        # (batch_norm) the running averages get no gradient, so RAdam leaves them where they
        # were; they take the values the forward pass computed instead
        updates, opt_state = parts.optimizer.update(grads, learner.opt_state, learner.params)
        params = {**optax.apply_updates(learner.params, updates), **new_stats}
        finite = learner.finite & jnp.isfinite(loss) & norm_is_finite(grads)
        return Learner(params, opt_state, finite), (loss, q_mean)

    learner, (losses, q_means) = shuffled_minibatch_epochs(
        minibatch_step, learner, batch, key, config.update_epochs, config.num_minibatches
    )
    return learner, losses.mean(), q_means.mean()


def iterate(state: TrainState, config: Config, parts: Parts) -> tuple[TrainState, dict]:
    """One PQN iteration: roll out, Q(lambda) targets, minibatch epochs; returns the new state
    and this iteration's scalar metrics."""
    rng, rollout_key, update_key = jax.random.split(state.rng, 3)
    epsilon = epsilon_at(config, state.iteration)
    normalizer = state.normalizer  # frozen for the iteration (rljax.core.normalize)
    runner, transitions, completed, targets = collect(
        rollout_key, state.params, state.runner, epsilon, config, parts, normalizer
    )
    batch = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), Batch(
        normalize.observations(normalizer, transitions.obs), transitions.action, targets))
    learner, loss, q_mean = update(
        update_key, Learner(state.params, state.opt_state, jnp.ones((), bool)), batch, config, parts
    )
    # The divergence rule, once per iteration: anything non-finite returns the run to its state
    # before the iteration, and it never updates again.
    finite = learner.finite & all_finite(learner.params)
    (params, opt_state), diverged = guarded_update(
        state.diverged, finite, (learner.params, learner.opt_state), (state.params, state.opt_state)
    )
    episode_return, episode_length = mean_completed(completed, state.last_return, state.last_length)
    normalizer = normalize.update(normalizer, transitions.obs, transitions.reward,
                                  transitions.terminated | transitions.truncated, config.gamma)
    iteration = state.iteration + 1
    dtype = jnp.result_type(float)
    steps_before = state.iteration * config.update_epochs * config.num_minibatches
    metrics = {
        "env_steps": iteration * config.steps_per_iteration,
        "episode_return": episode_return,
        "episode_length": episode_length,
        "q_loss": loss.astype(dtype),
        "q_mean": q_mean.astype(dtype),
        "epsilon": jnp.asarray(epsilon, dtype),
        "learning_rate": learning_rate_at(config, steps_before).astype(dtype),
        "diverged": diverged,
    }
    new_state = state.replace(
        params=params, opt_state=opt_state, runner=runner, rng=rng, iteration=iteration,
        diverged=diverged, last_return=episode_return, last_length=episode_length,
        normalizer=normalizer,
    )
    return new_state, metrics


def run(state: TrainState, config: Config, num_iterations: int,
        progress: Callable[[dict[str, jax.Array]], Any] | None = None) -> tuple[TrainState, dict]:
    """`num_iterations` (a Python int) iterations as one `lax.scan`: (state, metrics
    [num_iterations]); `progress` as in `rljax.core.algorithm.run_iterations`."""
    return algorithm.run_iterations(iterate, make_parts(config), state, config, num_iterations, progress)


def train(
    rng: jax.Array, config: Config, progress: Callable[[dict[str, jax.Array]], Any] | None = None
) -> tuple[TrainState, dict[str, jax.Array]]:
    """A whole run: `run(init(rng, config), config, config.num_iterations, progress)`."""
    return algorithm.train(init, run, rng, config, progress)


def act(config: Config, state: TrainState, obs: jax.Array, key: jax.Array, greedy: bool = True,
        epsilon: float | jax.Array | None = None) -> jax.Array:
    """Actions int32[N] for observations [N, ...]: argmax Q, or epsilon-greedy with `epsilon`
    (default `config.epsilon_end`). The Q-network sees `obs` standardised by the state's frozen
    statistics (`normalize_observations`)."""
    q_values = make_parts(config).network.apply(state.params, normalize.observations(state.normalizer, obs))
    return q_network_action(q_values, key, greedy, config.epsilon_end if epsilon is None else epsilon)


def evaluate(key: jax.Array, config: Config, state: TrainState, num_episodes: int = 100,
             greedy: bool = True, epsilon: float | jax.Array | None = None) -> jax.Array:
    """Undiscounted returns float[num_episodes] of the Q-network's policy: greedy (argmax Q) or
    epsilon-greedy with `epsilon` (default `config.epsilon_end`)."""
    return algorithm.evaluate(act, make_parts(config), key, config, state, num_episodes,
                              greedy=greedy, epsilon=epsilon)


PRESETS = presets.for_algorithm("pqn")
"""Tuned Configs per environment (`tuned`), from `rljax.algos.presets`."""


def tuned(env_id: str, **overrides: Any) -> Config:
    """The Config tuned for `env_id` (PRESETS), with `overrides` applied to its fields.

    ValueError if `env_id` has no preset (the message lists those that have one).
    """
    return presets.tuned(Config, "pqn", env_id, overrides)
