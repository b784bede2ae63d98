"""Proximal Policy Optimization (the lecture's Algorithm 5) as one XLA program per config.

An iteration collects `num_steps` steps from `num_envs` environments, computes GAE advantages
that bootstrap from V(final observation) at a time-limit truncation, then takes
`update_epochs` passes of minibatch Adam over the batch on one of three surrogate objectives:
"clip" (L^CLIP), "kl_penalty" (the PPO paper's adaptive KL penalty) or "none" (r·A).

The policy head comes from the env's action space (`rljax.core.policies`): categorical for
Discrete, Gaussian with a learned state-independent log-std for a 1-D Box, whose samples are
clipped to the bounds for the env while the log-prob is of the unclipped sample.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import flax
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
    NON_NEGATIVE,
    POSITIVE,
    POSITIVE_INT,
    UNIT_INTERVAL,
    RolloutCounts,
    check_rollout_counts,
    config_dataclass,
    leaf,
    positive_number,
    static,
)
from rljax.envs import make
from rljax.core.networks import ActorCritic
from rljax.core.policies import Categorical, Gaussian, head_for
from rljax.core.returns import gae, standardize
from rljax.core.rollout import EnvRunner, Transition, init_runner, mean_completed, rollout
from rljax.core.training import (
    all_finite, guarded_update, linear_decay, norm_is_finite, shuffled_minibatch_epochs,
)


OBJECTIVES = ("clip", "kl_penalty", "none")


@config_dataclass
class Config(RolloutCounts):
    """PPO hyperparameters; defaults are PureJaxRL's and CleanRL's CartPole setting."""

    ALGORITHM = "PPO"
    ACTION_SPACES = ("Discrete", "Box")  # categorical or Gaussian head
    OBSERVATION_SPACES = ("Box",)  # images [H, W, C] through the CNN torsos, others flattened

    env_id: str = static("CartPole-v1", "environment id for rljax.make")
    total_timesteps: int = static(
        500_000, "environment steps over all envs (rounded down to iterations)", POSITIVE_INT
    )
    num_envs: int = static(4, "parallel environments", POSITIVE_INT)
    num_steps: int = static(128, "steps per environment per iteration (rollout length)", POSITIVE_INT)
    update_epochs: int = static(4, "passes over each batch", POSITIVE_INT)
    num_minibatches: int = static(
        4, "minibatches per epoch; must divide num_envs * num_steps", POSITIVE_INT
    )
    objective: str = static("clip", "surrogate: 'clip', 'kl_penalty' or 'none'", OBJECTIVES)
    clip_value_loss: bool = static(
        True, "clip V around its rollout value by clip_eps, as the peers do", (True, False)
    )
    normalize_advantages: bool = static(True, "standardise advantages per minibatch", (True, False))
    anneal_lr: bool = static(True, "decay the learning rate linearly to 0 over the run", (True, False))
    actor_hidden: tuple = static((64, 64), "actor torso layer sizes", HIDDEN_SIZES)
    critic_hidden: tuple = static((64, 64), "critic torso layer sizes", HIDDEN_SIZES)
    activation: str = static("tanh", "torso activation: 'tanh' or 'relu'", ("tanh", "relu"))
    reward_scale: float = static(
        1.0, "rewards are multiplied by this for learning (Brax's reward_scaling; metrics and "
        "evaluation see the env's rewards), > 0", positive_number
    )
    normalize_observations: bool = static(False, normalize.OBSERVATIONS_DOC, BOOL)
    normalize_rewards: bool = static(False, normalize.REWARDS_DOC, BOOL)
    learning_rate: float = leaf(2.5e-4, "Adam step size (initial value when annealed)", POSITIVE)
    gamma: float = leaf(0.99, "discount, in (0, 1]", HALF_OPEN_UNIT)
    gae_lambda: float = leaf(0.95, "GAE lambda, in [0, 1]", UNIT_INTERVAL)
    clip_eps: float = leaf(0.2, "ratio clip epsilon of L^CLIP (and of the value clip), > 0", POSITIVE)
    ent_coef: float = leaf(0.01, "entropy bonus coefficient", NON_NEGATIVE)
    vf_coef: float = leaf(0.5, "value loss coefficient", NON_NEGATIVE)
    max_grad_norm: float = leaf(0.5, "global gradient norm clip", POSITIVE)
    adam_eps: float = leaf(1e-5, "Adam epsilon", POSITIVE)
    kl_target: float = leaf(0.01, "'kl_penalty': target KL(pi_old || pi) per update", POSITIVE)
    kl_beta_init: float = leaf(1.0, "'kl_penalty': initial penalty coefficient beta", NON_NEGATIVE)

    def __post_init__(self) -> None:
        check_env_id(self)
        check_rollout_counts(self, self.num_minibatches)

    @property
    def batch_size(self) -> int:
        """Transitions per iteration (= steps_per_iteration)."""
        return self.steps_per_iteration

    @property
    def minibatch_size(self) -> int:
        """Transitions per minibatch."""
        return self.batch_size // self.num_minibatches


@flax.struct.dataclass
class TrainState:
    """Everything a run needs to continue bit-identically."""

    params: Any  # ActorCritic parameters
    opt_state: Any  # gradient-clip + Adam state
    runner: EnvRunner  # env states, current observations, episode trackers [num_envs]
    rng: jax.Array  # key for the next iteration
    iteration: jax.Array  # int32: iterations done (drives the lr schedule and env_steps)
    kl_beta: jax.Array  # float: the KL penalty coefficient ("kl_penalty" objective)
    diverged: jax.Array  # bool: a non-finite loss, gradient or parameter was seen
    last_return: jax.Array  # float: mean return of the latest completed episodes
    last_length: jax.Array  # float: their mean length
    normalizer: normalize.Normalizer  # running obs/return statistics (None where off)


class Batch(NamedTuple):
    """One iteration's experience flattened to [B] = [num_steps * num_envs]."""

    obs: jax.Array  # [B, *obs_shape]
    action: jax.Array  # int32[B] (Discrete) or float[B, d] (Box, the unclipped sample)
    log_prob: jax.Array  # [B] log pi_old(action | obs)
    value: jax.Array  # [B] V_old(obs)
    dist: Any  # pi_old's head input, logits [B, A] or GaussianParams [B, d] ("kl_penalty", else None)
    advantage: jax.Array  # [B] GAE advantage
    target: jax.Array  # [B] value target = advantage + V_old(obs)


class Learner(NamedTuple):
    """The carry of the minibatch updates."""

    params: Any
    opt_state: Any
    finite: jax.Array  # bool: every loss and gradient of this iteration so far was finite


def clipped_surrogate(ratio: jax.Array, advantages: jax.Array, clip_eps: float | jax.Array) -> jax.Array:
    """Per-sample L^CLIP, float[...] (to be maximised):

        L = min(r·A, clip(r, 1-eps, 1+eps)·A)
          = min(r, 1+eps)·A  if A >= 0,   max(r, 1-eps)·A  if A < 0.

    The ratio's incentive to move is removed once it leaves [1-eps, 1+eps] in the direction
    the advantage favours; in the other direction the unclipped, pessimistic term stays.
    """
    clipped = jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps)
    return jnp.minimum(ratio * advantages, clipped * advantages)


def importance_weighted_surrogate(ratio: jax.Array, advantages: jax.Array) -> jax.Array:
    """Per-sample plain surrogate r·A, float[...] (TRPO's objective without its constraint)."""
    return ratio * advantages


def kl_penalty_update(beta: jax.Array, kl: jax.Array, kl_target: float | jax.Array) -> jax.Array:
    """The PPO paper's adaptive penalty coefficient after an update with mean KL `kl`:

        beta / 2  if kl < kl_target / 1.5
        beta * 2  if kl > kl_target * 1.5
        beta      otherwise.
    """
    beta = jnp.where(kl < kl_target / 1.5, beta / 2.0, beta)
    return jnp.where(kl > kl_target * 1.5, beta * 2.0, beta)


def value_loss(
    values: jax.Array,
    old_values: jax.Array,
    targets: jax.Array,
    clip_eps: float | jax.Array,
    clip: bool,
) -> jax.Array:
    """Scalar value loss 0.5·E[(V - target)^2]; with `clip`, the peers' pessimistic form

        V_clip = V_old + clip(V - V_old, -eps, eps)
        loss   = 0.5·E[max((V - target)^2, (V_clip - target)^2)].
    """
    unclipped = jnp.square(values - targets)
    if not clip:
        return 0.5 * unclipped.mean()
    clipped_values = old_values + jnp.clip(values - old_values, -clip_eps, clip_eps)
    return 0.5 * jnp.maximum(unclipped, jnp.square(clipped_values - targets)).mean()


def approx_kl(log_ratio: jax.Array) -> jax.Array:
    """Scalar low-variance estimate of KL(pi_old || pi): E[(r - 1) - log r]."""
    return jnp.mean(jnp.expm1(log_ratio) - log_ratio)


def ppo_loss(
    params: Any,
    minibatch: Batch,
    kl_beta: jax.Array,
    config: Config,
    network: ActorCritic,
    head: Categorical | Gaussian | None = None,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Scalar loss to minimise and its parts:

        loss = -E[surrogate] (+ beta·E[KL(pi_old || pi)]) + vf_coef·L^VF - ent_coef·E[H(pi)]

    `head` is the policy head of the network's output (default: categorical).
    """
    if head is None:
        head = Categorical(network.num_actions)
    dist, values = network.apply(params, minibatch.obs)
    log_prob = head.log_prob(dist, minibatch.action)
    log_ratio = log_prob - minibatch.log_prob
    ratio = jnp.exp(log_ratio)
    advantages = minibatch.advantage
    if config.normalize_advantages:
        advantages = standardize(advantages)

    if config.objective == "clip":
        policy_loss = -clipped_surrogate(ratio, advantages, config.clip_eps).mean()
    else:
        policy_loss = -importance_weighted_surrogate(ratio, advantages).mean()
    if config.objective == "kl_penalty":
        policy_loss = policy_loss + kl_beta * head.kl(minibatch.dist, dist).mean()

    v_loss = value_loss(
        values, minibatch.value, minibatch.target, config.clip_eps, config.clip_value_loss
    )
    entropy = head.entropy(dist).mean()
    loss = policy_loss + config.vf_coef * v_loss - config.ent_coef * entropy
    aux = {
        "policy_loss": policy_loss,
        "value_loss": v_loss,
        "entropy": entropy,
        "approx_kl": approx_kl(log_ratio),
        "clip_fraction": jnp.mean((jnp.abs(ratio - 1.0) > config.clip_eps).astype(ratio.dtype)),
    }
    return loss, aux


class Parts(NamedTuple):
    """The fixed, non-pytree pieces a config builds: env, policy head, network, optimizer."""

    env: Any
    env_params: Any
    network: ActorCritic
    optimizer: optax.GradientTransformation
    head: Categorical | Gaussian


def make_parts(config: Config) -> Parts:
    """The env, the policy head of its action space, the actor-critic and the optimizer
    (gradient clip, then Adam without lr)."""
    env, env_params = make(config.env_id)
    head = head_for(env.action_space(env_params))
    network = ActorCritic(
        num_actions=head.output_dim,
        actor_hidden=config.actor_hidden,
        critic_hidden=config.critic_hidden,
        activation=config.activation,
        log_std_init=head.log_std_init,
        obs_ndim=len(env.observation_space(env_params).shape),
    )
    # The learning rate is applied by hand from the iteration counter, so a chunked run and a
    # full run follow the same schedule (and the rate can be a vmapped leaf).
    optimizer = optax.chain(
        optax.clip_by_global_norm(config.max_grad_norm),
        optax.scale_by_adam(eps=config.adam_eps),
    )
    return Parts(env, env_params, network, optimizer, head)


def init(rng: jax.Array, config: Config) -> TrainState:
    """A fresh TrainState: initialised network and optimizer, reset environments."""
    parts = make_parts(config)
    params_key, env_key, run_key = jax.random.split(rng, 3)
    obs_shape = parts.env.observation_space(parts.env_params).shape
    params = parts.network.init(params_key, jnp.zeros(obs_shape, jnp.result_type(float)))
    return TrainState(
        params=params,
        opt_state=parts.optimizer.init(params),
        runner=init_runner(env_key, parts.env, parts.env_params, config.num_envs),
        rng=run_key,
        kl_beta=jnp.asarray(config.kl_beta_init, jnp.result_type(float)),
        normalizer=normalize.init(
            config.normalize_observations, config.normalize_rewards, obs_shape, config.num_envs
        ),
        **algorithm.bookkeeping(),
    )


def collect(
    key: jax.Array,
    params: Any,
    runner: EnvRunner,
    config: Config,
    parts: Parts,
    normalizer: normalize.Normalizer = normalize.OFF,
) -> tuple[EnvRunner, Transition, Any, jax.Array, jax.Array]:
    """Roll out the current policy and compute GAE.

    Returns (runner, transitions [T, N], completed episodes [T, N], advantages [T, N],
    targets [T, N]). V(next observation) is one batched critic pass over all T·N final
    observations, so a truncated step's target is r + gamma·V(final observation). The
    networks see observations normalised by `normalizer` and GAE its scaled rewards; the
    transitions keep the env's raw observations and rewards.
    """
    network, head = parts.network, parts.head

    # the logits' dtype (the networks', default float), in which `head.sample` draws its noise;
    # observations may be narrower (MinAtar's float32 under x64) or not floats at all
    dtype = jnp.result_type(float)

    def policy_noise(step_key):  # drawn for all steps before the rollout's scan
        return head.noise(step_key, (config.num_envs,), dtype)

    def policy(params, obs, noise):
        dist, value = network.apply(params, normalize.observations(normalizer, obs))
        action = head.sample_from_noise(dist, noise)
        extras = {"log_prob": head.log_prob(dist, action), "value": value}
        if config.objective == "kl_penalty":  # the exact KL needs pi_old's whole distribution
            extras["dist"] = dist
        return action, extras

    runner, transitions, completed = rollout(
        key, runner, policy, params, parts.env, parts.env_params, config.num_steps, head.to_env,
        policy_noise,
    )
    next_values = network.apply(
        params, normalize.observations(normalizer, transitions.next_obs), method=ActorCritic.value
    )
    rewards = normalize.rewards(normalizer, transitions.reward)
    if config.reward_scale != 1.0:  # static: the default program has no extra multiply
        rewards = rewards * jnp.asarray(config.reward_scale, rewards.dtype)
    advantages, targets = gae(
        rewards,
        transitions.extras["value"],
        next_values,
        transitions.terminated,
        transitions.truncated,
        config.gamma,
        config.gae_lambda,
    )
    return runner, transitions, completed, advantages, targets


def flatten_batch(transitions: Transition, advantages: jax.Array, targets: jax.Array) -> Batch:
    """[T, N, ...] experience as a Batch with leading axis [T·N]."""
    batch = Batch(
        obs=transitions.obs,
        action=transitions.action,
        log_prob=transitions.extras["log_prob"],
        value=transitions.extras["value"],
        dist=transitions.extras.get("dist"),
        advantage=advantages,
        target=targets,
    )
    return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), batch)


def update(
    key: jax.Array,
    learner: Learner,
    batch: Batch,
    kl_beta: jax.Array,
    lr: jax.Array,
    config: Config,
    parts: Parts,
) -> tuple[Learner, dict[str, jax.Array]]:
    """`update_epochs` shuffled passes of `num_minibatches` Adam steps.

    Returns the learner (with `finite` False if any loss or gradient was non-finite) and each
    loss part averaged over all minibatch steps. The divergence rule is applied by the caller
    once per iteration, which is cheaper than selecting the whole state after every step.
    """

    def minibatch_step(learner: Learner, minibatch: Batch):
        grad_fn = jax.value_and_grad(ppo_loss, has_aux=True)
        (loss, aux), grads = grad_fn(
            learner.params, minibatch, kl_beta, config, parts.network, parts.head
        )
        updates, opt_state = parts.optimizer.update(grads, learner.opt_state, learner.params)
        params = optax.apply_updates(learner.params, jax.tree.map(lambda u: -lr * u, updates))
        finite = learner.finite & jnp.isfinite(loss) & norm_is_finite(grads)
        return Learner(params, opt_state, finite), aux

    learner, aux = shuffled_minibatch_epochs(
        minibatch_step, learner, batch, key, config.update_epochs, config.num_minibatches
    )
    return learner, jax.tree.map(jnp.mean, aux)


def iterate(state: TrainState, config: Config, parts: Parts) -> tuple[TrainState, dict]:
    """One PPO iteration; returns the new state and this iteration's scalar metrics."""
    rng, rollout_key, update_key = jax.random.split(state.rng, 3)
    runner, transitions, completed, advantages, targets = collect(
        rollout_key, state.params, state.runner, config, parts, state.normalizer
    )
    batch = flatten_batch(transitions, advantages, targets)
    batch = batch._replace(obs=normalize.observations(state.normalizer, batch.obs))
    lr = linear_decay(config.learning_rate, state.iteration, config.num_iterations, config.anneal_lr)
    learner, losses = update(
        update_key,
        Learner(state.params, state.opt_state, jnp.ones((), bool)),
        batch,
        state.kl_beta,
        lr,
        config,
        parts,
    )
    # The divergence rule: a non-finite loss, gradient or parameter anywhere in this iteration
    # returns the run to its state before the iteration, and it never updates again.
    finite = learner.finite & all_finite(learner.params)
    (params, opt_state), diverged = guarded_update(
        state.diverged, finite, (learner.params, learner.opt_state), (state.params, state.opt_state)
    )
    kl_beta = state.kl_beta
    if config.objective == "kl_penalty":
        new_dist = parts.network.apply(params, batch.obs, method=ActorCritic.distribution)
        kl = parts.head.kl(batch.dist, new_dist).mean()
        kl_beta = jnp.where(diverged, kl_beta, kl_penalty_update(kl_beta, kl, config.kl_target))
    episode_return, episode_length = mean_completed(
        completed, state.last_return, state.last_length
    )
    normalizer = normalize.update(
        state.normalizer, transitions.obs, transitions.reward,
        jnp.logical_or(transitions.terminated, transitions.truncated), config.gamma,
    )
    iteration = state.iteration + 1
    metrics = {
        "env_steps": iteration * config.steps_per_iteration,
        "episode_return": episode_return,
        "episode_length": episode_length,
        "episodes_completed": jnp.sum(completed.done).astype(jnp.int32),
        **losses,
        "learning_rate": lr,
        "kl_beta": kl_beta,
        "diverged": diverged,
    }
    new_state = state.replace(
        params=params, opt_state=opt_state, runner=runner, rng=rng, iteration=iteration,
        kl_beta=kl_beta, diverged=diverged, last_return=episode_return, last_length=episode_length,
        normalizer=normalizer,
    )
    return new_state, metrics


def run(
    state: TrainState,
    config: Config,
    num_iterations: int,
    progress: Callable[[dict], Any] | None = None,
) -> tuple[TrainState, dict[str, jax.Array]]:
    """`num_iterations` (a Python int) iterations as one `lax.scan`: (state, metrics
    [num_iterations]); `progress` as in `rljax.core.algorithm.run_iterations`."""
    return algorithm.run_iterations(iterate, make_parts(config), state, config, num_iterations, progress)


def train(
    rng: jax.Array, config: Config, progress: Callable[[dict], Any] | None = None
) -> tuple[TrainState, dict[str, jax.Array]]:
    """A whole run: `run(init(rng, config), config, config.num_iterations, progress)`."""
    return algorithm.train(init, run, rng, config, progress)


def act(config: Config, state: TrainState, obs: jax.Array, key: jax.Array, greedy: bool = True) -> jax.Array:
    """Env actions for observations [N, ...]: int32[N] (Discrete) or float[N, d] (Box).

    Greedy: the most probable action (a Gaussian's mean); else sampled. A Box action is
    clipped to the bounds, as in training. Observations are normalised by the state's frozen
    statistics (`normalize_observations`).
    """
    parts = make_parts(config)
    obs = normalize.observations(state.normalizer, obs)
    dist = parts.network.apply(state.params, obs, method=ActorCritic.distribution)
    return parts.head.act(key, dist, greedy)


def evaluate(
    key: jax.Array,
    config: Config,
    state: TrainState,
    num_episodes: int = 100,
    greedy: bool = True,
) -> jax.Array:
    """Undiscounted returns float[num_episodes] of complete episodes, acting greedily (the most
    probable action) or sampling; jittable (`num_episodes`, `greedy` static), vmappable."""
    return algorithm.evaluate(act, make_parts(config), key, config, state, num_episodes, greedy=greedy)


PRESETS = presets.for_algorithm("ppo")
"""Tuned Configs per environment (`tuned`), from `rljax.algos.presets`."""


def tuned(env_id: str, **overrides: Any) -> Config:
    """The Config tuned for `env_id` (PRESETS), with `overrides` applied to its fields.

    ValueError if `env_id` has no preset (the message lists those that have one).
    """
    return presets.tuned(Config, "ppo", env_id, overrides)
