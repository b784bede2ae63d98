"""REINFORCE (Monte-Carlo policy gradient), with or without a learned state-value baseline.

Sutton and Barto's episodic algorithm, batched: every update, each of `num_envs` environments
plays ONE complete episode from a fresh reset under the current policy, and the policy moves along

    g = (1/N) sum_episodes sum_t  gamma^t * w_t * grad ln pi(A_t | S_t),
    w_t = G_t                  (baseline="none")
    w_t = G_t - V(S_t)         (baseline="value"; V is fit to G_t by least squares)

with G_t = sum_{k>=t} gamma^(k-t) R_{k+1} the exact return-to-go of the episode
(`rljax.core.returns.discounted_returns`; with the baseline, a return cut by the time limit is
completed from V, below). The gamma^t factor is the textbook's
(`discount_weighting=True`); most implementations drop it, which `discount_weighting=False` does.
With `normalize_returns` the weights w_t are shifted and scaled to zero mean and unit standard
deviation over the real steps of the batch before they multiply the gradient. `ent_coef` adds
an entropy bonus per real step, in the surrogate's units (its per-step weights are of order one
once standardised, as PPO's advantages are).

Fixed shapes: an episode is at most `max_steps_in_episode` (500) steps, so an update is a
`lax.scan` of 500 steps of N environments; once an env's episode has ended, its later steps
(the rollout helper has auto-reset it) are masked out of the loss, the metrics and `env_steps`.
That costs a whole 500-step scan per update even while episodes are short: it is inherent in
one-episode-per-update Monte-Carlo with fixed shapes, and is why `total_timesteps` counts step
*slots* (num_envs x 500 per update), an upper bound on the real steps in `metrics["env_steps"]`.

The 500-step time limit. Plain REINFORCE has no V, so a cut episode's return-to-go is the sum
of the rewards actually received: exactly unbiased for the expected discounted return of the
first 500 steps. With the baseline (`bootstrap_truncation=True`, the default) an episode cut
by the time limit, not terminated, is completed from the baseline as Gymnasium's
terminated/truncated split intends:

    G_t = sum_{t<=k<T} gamma^(k-t) R_{k+1} + gamma^(T-t) V(S_T),

so the objective is the discounted return of the unlimited task, as for PPO. Without it, when
no episode of a batch reaches Acrobot's goal every return-to-go is a function of t alone,
-(1 - gamma^(T-t)) / (1 - gamma), which a baseline of the state cannot fit; with it they are all
about V's -1 / (1 - gamma).

The defaults (2 episodes per update, `ent_coef` 0.01, the bootstrap) and how they were chosen:
docs/preset_sources.md.

Actions: the policy head comes from the env's action space (`rljax.core.policies`), categorical for
Discrete and Gaussian for a 1-D Box (clipped to the bounds for the env, log-prob of the
unclipped sample), as in PPO.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import optax

from rljax.envs import make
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
    IterationCounts,
    config_dataclass,
    leaf,
    static,
)
from rljax.core.networks import PolicyNetwork, ValueNetwork
from rljax.core.policies import Categorical, Gaussian, head_for
from rljax.core.returns import (
    alive_mask,
    bootstrapped_returns,
    discounted_returns,
    masked_standardise,
)
from rljax.core.rollout import init_runner, rollout
from rljax.core.training import all_finite, guarded_update


@config_dataclass
class Config(IterationCounts):
    """REINFORCE hyperparameters: `static` fields fix the program, `leaf` fields are vmappable."""

    ALGORITHM = "REINFORCE"
    # What a saved config without these fields ran with (`rljax.core.config.from_dict`): resuming
    # a run saved before they existed continues the same program.
    FIELDS_ADDED_LATER = {"ent_coef": 0.0, "bootstrap_truncation": False}
    ACTION_SPACES = ("Discrete", "Box")  # categorical or Gaussian head
    OBSERVATION_SPACES = ("Box",)  # any shape: flattened for the MLPs

    env_id: str = static("CartPole-v1", "environment id (rljax.make)")
    num_envs: int = static(2, "parallel environments = complete episodes per update", POSITIVE_INT)
    total_timesteps: int = static(
        1_000_000, "budget of env-step slots; each update uses num_envs x max_steps_in_episode",
        POSITIVE_INT,
    )
    optimizer: str = static(
        "adam", "policy optimizer: 'adam' or 'sgd' (plain gradient ascent)", ("adam", "sgd")
    )
    baseline: str = static(
        "value", "'none' (plain REINFORCE) or 'value' (learned V(s) baseline)", ("none", "value")
    )
    normalize_returns: bool = static(
        True, "standardise the weights G_t (- V(S_t)) over the batch's real steps", BOOL
    )
    discount_weighting: bool = static(
        True, "multiply step t's term by gamma^t as in Sutton and Barto (False: drop it)", BOOL
    )
    policy_hidden: tuple = static((64, 64), "policy MLP hidden sizes", HIDDEN_SIZES)
    value_hidden: tuple = static((64, 64), "baseline MLP hidden sizes", HIDDEN_SIZES)
    activation: str = static("tanh", "hidden activation: 'tanh' or 'relu'", ("tanh", "relu"))
    learning_rate: float = leaf(3e-3, "policy step size alpha", POSITIVE)
    value_learning_rate: float = leaf(
        3e-3, "baseline step size (always Adam, so a policy step-size sweep leaves V sane)", POSITIVE
    )
    gamma: float = leaf(0.99, "discount factor in (0, 1]", HALF_OPEN_UNIT)
    bootstrap_truncation: bool = static(
        True,
        "baseline='value': complete a return cut by the time limit with gamma^(T-t) V(final obs)"
        " (plain REINFORCE has no V and never bootstraps)",
        BOOL,
    )
    normalize_observations: bool = static(False, normalize.OBSERVATIONS_DOC, BOOL)
    normalize_rewards: bool = static(False, normalize.REWARDS_DOC, BOOL)
    ent_coef: float = leaf(
        0.01, "entropy bonus per real step, in the surrogate's units (PPO's ent_coef scale), >= 0",
        NON_NEGATIVE,
    )

    def __post_init__(self) -> None:
        check_env_id(self)
        if self.total_timesteps < self.steps_per_iteration:
            raise ValueError(
                f"Config.total_timesteps = {self.total_timesteps} is invalid: must be at least "
                f"num_envs x max_steps_in_episode = {self.steps_per_iteration} (one update)"
            )

    @property
    def max_steps_in_episode(self) -> int:
        """The env's time limit: the length of the per-update scan."""
        return int(make(self.env_id)[1].max_steps_in_episode)

    @property
    def steps_per_iteration(self) -> int:
        """Env-step slots per update, all envs (real steps are fewer when episodes end early)."""
        return self.num_envs * self.max_steps_in_episode


EARLIER_DEFAULTS = presets.REINFORCE_EARLIER_DEFAULTS
"""The fields whose defaults changed on 2026-12-18, at their earlier values: the notes' REINFORCE
(no entropy bonus, pure Monte-Carlo returns, 8 episodes per update), which the lecture's
experiment and the CartPole preset keep."""


@flax.struct.dataclass
class TrainState:
    """Everything a run needs to resume bit-identically.

    There is no EnvRunner: every update starts N fresh episodes, so nothing about the
    environments carries from one update to the next.
    """

    params: dict  # {"policy": ..., "value": ... (baseline="value" only)}
    opt_state: Any  # the policy optimizer's state
    value_opt_state: Any  # the baseline's Adam state (None without a baseline)
    rng: jax.Array  # typed key; each update splits its key off this
    iteration: jax.Array  # int32[]: updates done
    env_steps: jax.Array  # int32[]: real (unmasked) env steps so far, all envs
    diverged: jax.Array  # bool[]: a non-finite loss, gradient or parameter was seen
    last_return: jax.Array  # float[]: mean return of the last update's episodes
    last_length: jax.Array  # float[]: their mean length
    normalizer: normalize.Normalizer  # running obs/return statistics (None where off)


def _networks(
    config: Config, env: Any, env_params: Any
) -> tuple[Categorical | Gaussian, PolicyNetwork, ValueNetwork]:
    """The policy head of the env's action space, the policy network and the baseline."""
    head = head_for(env.action_space(env_params))
    obs_ndim = len(env.observation_space(env_params).shape)
    policy = PolicyNetwork(
        head.output_dim, config.policy_hidden, config.activation, head.log_std_init, obs_ndim
    )
    value = ValueNetwork(config.value_hidden, config.activation, obs_ndim)
    return head, policy, value


class Parts(NamedTuple):
    """The fixed, non-pytree pieces a config builds: env, policy head, networks, optimizers."""

    env: Any
    env_params: Any
    head: Categorical | Gaussian
    policy: PolicyNetwork
    value: ValueNetwork
    policy_optimizer: optax.GradientTransformation  # Adam or SGD at learning_rate
    value_optimizer: optax.GradientTransformation  # Adam at value_learning_rate


def make_parts(config: Config) -> Parts:
    """The env, the policy head of its action space, the two networks and their optimizers."""
    env, env_params = make(config.env_id)
    head, policy, value = _networks(config, env, env_params)
    sgd_or_adam = optax.adam if config.optimizer == "adam" else optax.sgd
    return Parts(env, env_params, head, policy, value, sgd_or_adam(config.learning_rate),
                 optax.adam(config.value_learning_rate))


def init(rng: jax.Array, config: Config) -> TrainState:
    """A fresh TrainState: initialised networks and optimizers, counters at zero."""
    parts = make_parts(config)
    rng, policy_key, value_key = jax.random.split(rng, 3)
    obs_shape = parts.env.observation_space(parts.env_params).shape
    dummy_obs = jnp.zeros(obs_shape, jnp.result_type(float))
    params = {"policy": parts.policy.init(policy_key, dummy_obs)}
    value_opt_state = None
    if config.baseline == "value":
        params["value"] = parts.value.init(value_key, dummy_obs)
        value_opt_state = parts.value_optimizer.init(params["value"])
    return TrainState(
        params=params,
        opt_state=parts.policy_optimizer.init(params["policy"]),
        value_opt_state=value_opt_state,
        rng=rng,
        env_steps=jnp.zeros((), jnp.int32),
        normalizer=normalize.init(
            config.normalize_observations, config.normalize_rewards, obs_shape, config.num_envs
        ),
        **algorithm.bookkeeping(),
    )


def policy_gradient_loss(
    log_probs: jax.Array,
    weights: jax.Array,
    mask: jax.Array,
    gamma: float | jax.Array,
    discount_weighting: bool,
) -> jax.Array:
    """The REINFORCE surrogate, float[]: its gradient is minus the estimator g above.

        L = -(1/N) sum_n sum_t mask_tn * gamma^t * w_tn * ln pi(A_tn | S_tn)

    `log_probs`, `weights` (held constant) and `mask` are [T, N], with t the step within
    the episode (every episode starts at t = 0).
    """
    num_steps, num_episodes = log_probs.shape
    weights = jax.lax.stop_gradient(weights)
    if discount_weighting:
        step = jnp.arange(num_steps, dtype=log_probs.dtype)
        weights = weights * (gamma ** step)[:, None]
    return -jnp.sum(jnp.where(mask, weights * log_probs, 0.0)) / num_episodes


class Episodes(NamedTuple):
    """One complete episode per env, padded to the time limit T; leaves [T, N] unless noted."""

    obs: jax.Array  # [T, N, *obs_shape]
    action: jax.Array  # int32[T, N] (Discrete) or float[T, N, d] (Box, unclipped samples)
    reward: jax.Array  # [T, N]
    mask: jax.Array  # [T, N] bool: the step belongs to the env's episode (not after its end)
    returns: jax.Array  # [T, N]: exact returns-to-go G_t (meaningful where mask)
    episode_return: jax.Array  # [N]: undiscounted return of each env's episode
    episode_length: jax.Array  # [N] int32: its length = real steps
    final_obs: jax.Array  # [N, *obs_shape]: the observation after the last step of the scan
    reached_limit: jax.Array  # [N] bool: the episode was cut by the time limit, not terminated


def collect_episodes(
    key: jax.Array,
    config: Config,
    policy_params: Any,
    env: Any,
    env_params: Any,
    normalizer: normalize.Normalizer = normalize.OFF,
) -> Episodes:
    """Reset N envs and play one whole episode each under the policy (a T-step `lax.scan`).

    The policy sees observations normalised by `normalizer`, and the returns-to-go are of its
    scaled rewards; the other fields keep the env's raw observations and rewards.
    """
    head, policy_net, _ = _networks(config, env, env_params)
    reset_key, rollout_key = jax.random.split(key)

    def act(params, obs, key):
        return head.sample(key, policy_net.apply(params, normalize.observations(normalizer, obs))), None

    runner = init_runner(reset_key, env, env_params, config.num_envs)
    _, batch, completed = rollout(
        rollout_key,
        runner,
        act,
        policy_params,
        env,
        env_params,
        config.max_steps_in_episode,
        head.to_env,
    )
    mask = alive_mask(batch.terminated, batch.truncated)
    # Pure Monte-Carlo: zeros for next_values, so neither termination nor the cut bootstraps.
    returns = discounted_returns(
        normalize.rewards(normalizer, batch.reward), batch.terminated, batch.truncated, jnp.zeros_like(batch.reward), config.gamma
    )
    ended = jnp.logical_and(mask, completed.done)  # the episode's last step
    return Episodes(
        obs=batch.obs,
        action=batch.action,
        reward=batch.reward,
        mask=mask,
        returns=returns,
        episode_return=jnp.sum(jnp.where(ended, completed.returns, 0.0), axis=0),
        episode_length=jnp.sum(mask, axis=0).astype(jnp.int32),
        # The scan is as long as the time limit, so a cut can only come at its last step.
        final_obs=batch.next_obs[-1],
        reached_limit=jnp.logical_and(mask[-1], jnp.logical_not(batch.terminated[-1])),
    )


class Gradients(NamedTuple):
    """One update's losses and gradients (`loss_gradients`)."""

    policy_loss: jax.Array  # float[]: the surrogate L of `policy_gradient_loss`
    entropy: jax.Array  # float[]: mean policy entropy over the real steps
    value_loss: jax.Array  # float[]: mean (V(S_t) - G_t)^2 over the real steps (0 without V)
    policy_grads: Any  # dL/d(policy params): minus the estimator g
    value_grads: Any  # d(value_loss)/d(value params), or None without a baseline


def loss_gradients(
    params: dict, batch: Episodes, config: Config, env: Any, env_params: Any
) -> Gradients:
    """The losses and gradients of one update on `batch` ([T, N] episodes), a pure function.

    The weights are w_t = G_t - V(S_t) with baseline="value" (V from `params["value"]`,
    before its own update; G_t completed by `bootstrapped_returns` with
    `bootstrap_truncation`, and V fit to that G_t), w_t = G_t otherwise; standardised over
    the real steps with `normalize_returns`. The policy gradient is that of
    L - ent_coef * (1/N) sum_n sum_t mask_tn H(pi(.|S_tn)): the entropy bonus per real step,
    summed per episode as L is.
    """
    head, policy_net, value_net = _networks(config, env, env_params)
    mask, returns = batch.mask, batch.returns
    count = jnp.maximum(jnp.sum(mask), 1)
    if config.baseline == "value" and config.bootstrap_truncation:
        final_values = jax.lax.stop_gradient(value_net.apply(params["value"], batch.final_obs))
        returns = bootstrapped_returns(returns, batch.reached_limit, final_values, config.gamma)

    def value_loss_fn(value_params):
        values = value_net.apply(value_params, batch.obs)
        return jnp.sum(jnp.where(mask, (values - returns) ** 2, 0.0)) / count, values

    if config.baseline == "value":
        (value_loss, values), value_grads = jax.value_and_grad(value_loss_fn, has_aux=True)(
            params["value"]
        )
        weights = returns - values
    else:
        value_loss, value_grads, weights = jnp.zeros((), returns.dtype), None, returns
    if config.normalize_returns:
        weights = masked_standardise(weights, mask)

    def policy_loss_fn(policy_params):
        dist = policy_net.apply(policy_params, batch.obs)
        log_probs = head.log_prob(dist, batch.action)
        loss = policy_gradient_loss(
            log_probs, weights, mask, config.gamma, config.discount_weighting
        )
        entropy_sum = jnp.sum(jnp.where(mask, head.entropy(dist), 0.0))
        bonus = config.ent_coef * entropy_sum / mask.shape[1]  # per episode, like the surrogate
        return loss - bonus, (loss, entropy_sum / count)

    (_, (policy_loss, entropy)), policy_grads = jax.value_and_grad(policy_loss_fn, has_aux=True)(
        params["policy"]
    )
    return Gradients(policy_loss, entropy, value_loss, policy_grads, value_grads)


def iterate(state: TrainState, config: Config, parts: Parts) -> tuple[TrainState, dict]:
    """One update: N fresh episodes, returns-to-go, one guarded gradient step; returns the new
    state and this update's metrics."""
    env, env_params = parts.env, parts.env_params
    policy_opt, value_opt = parts.policy_optimizer, parts.value_optimizer
    rng, episodes_key = jax.random.split(state.rng)
    batch = collect_episodes(
        episodes_key, config, state.params["policy"], env, env_params, state.normalizer
    )
    # Every update plays fresh episodes: the running returns start at 0 and only real steps count.
    normalizer = normalize.update(
        normalize.restart_returns(state.normalizer), batch.obs, batch.reward,
        jnp.logical_not(batch.mask), config.gamma, batch.mask,
    )
    batch = batch._replace(
        obs=normalize.observations(state.normalizer, batch.obs),
        final_obs=normalize.observations(state.normalizer, batch.final_obs),
    )
    real_steps = jnp.sum(batch.episode_length).astype(jnp.int32)
    grads = loss_gradients(state.params, batch, config, env, env_params)
    updates, opt_state = policy_opt.update(
        grads.policy_grads, state.opt_state, state.params["policy"]
    )
    new_params = {"policy": optax.apply_updates(state.params["policy"], updates)}
    value_opt_state = state.value_opt_state
    if config.baseline == "value":
        updates, value_opt_state = value_opt.update(
            grads.value_grads, state.value_opt_state, state.params["value"]
        )
        new_params["value"] = optax.apply_updates(state.params["value"], updates)

    finite = all_finite(
        grads.policy_loss, grads.value_loss, grads.policy_grads, grads.value_grads, new_params
    )
    (params, opt_state, value_opt_state), diverged = guarded_update(
        state.diverged,
        finite,
        (new_params, opt_state, value_opt_state),
        (state.params, state.opt_state, state.value_opt_state),
    )
    dtype = jnp.result_type(float)
    mean_return = jnp.mean(batch.episode_return).astype(dtype)
    mean_length = jnp.mean(batch.episode_length.astype(dtype))
    env_steps = state.env_steps + real_steps
    state = state.replace(
        params=params,
        opt_state=opt_state,
        value_opt_state=value_opt_state,
        rng=rng,
        iteration=state.iteration + 1,
        env_steps=env_steps,
        diverged=diverged,
        last_return=mean_return,
        last_length=mean_length,
        normalizer=normalize.restart_returns(normalizer),
    )
    metrics = {
        "env_steps": env_steps,
        "episode_return": mean_return,
        "episode_length": mean_length,
        "policy_loss": grads.policy_loss,
        "value_loss": grads.value_loss,
        "entropy": grads.entropy,
        "diverged": diverged,
        "learning_rate": jnp.asarray(config.learning_rate, dtype),
        # per-env return of this update's episode, in env order: the episode sequence
        "episode_returns": batch.episode_return.astype(dtype),
    }
    return state, metrics


def run(state: TrainState, config: Config, num_iterations: int,
        progress: Callable[[dict], Any] | None = None) -> tuple[TrainState, dict]:
    """`num_iterations` updates as one `lax.scan`; metrics have leading axis [num_iterations].

    Besides the scalar metrics, `metrics["episode_returns"]` is float[num_iterations, num_envs]:
    the return of each env's episode in each update (progress gets only the scalar metrics).
    """
    return algorithm.run_iterations(iterate, make_parts(config), state, config, num_iterations, progress)


def train(
    rng: jax.Array, config: Config, progress: Callable[[dict], Any] | None = None
) -> tuple[TrainState, dict]:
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
    return parts.head.act(key, parts.policy.apply(state.params["policy"], obs), greedy)


def evaluate(
    key: jax.Array, config: Config, state: TrainState, num_episodes: int = 100, greedy: bool = True
) -> jax.Array:
    """Undiscounted returns float[num_episodes] of complete episodes under the trained policy.

    `greedy` takes the most probable action; otherwise actions are sampled. Jittable, vmappable.
    """
    return algorithm.evaluate(act, make_parts(config), key, config, state, num_episodes, greedy=greedy)


PRESETS = presets.for_algorithm("reinforce")
"""Tuned Configs per environment (`tuned`), from `rljax.algos.presets`."""


def tuned(env_id: str, **overrides: Any) -> Config:
    """The Config tuned for `env_id` (PRESETS), with `overrides` applied to its fields.

    ValueError if `env_id` has no preset (the message lists those that have one).
    """
    return presets.tuned(Config, "reinforce", env_id, overrides)
