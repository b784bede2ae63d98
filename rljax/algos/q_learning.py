"""Tabular Q-learning (the notes' algorithm box) on FrozenLake-v1, and value iteration for Q*.

N environments step in lock-step under one epsilon-greedy policy; after each step the table is
updated with the notes' rule Q(S,A) += alpha [R + gamma max_a Q(S',a) - Q(S,A)]. The whole run is
one `lax.scan` over iterations, each a `lax.scan` over `num_steps` steps of the N environments.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from rljax.envs import make
from rljax.algos import presets
from rljax.algos.registry import check_env_id
from rljax.core import algorithm
from rljax.core.config import (
    FINITE,
    HALF_OPEN_UNIT,
    POSITIVE_INT,
    UNIT_INTERVAL,
    RolloutCounts,
    check_choice,
    check_rollout_counts,
    config_dataclass,
    leaf,
    static,
)
from rljax.envs.frozen_lake import MAPS
from rljax.core.policies import greedy_action
from rljax.core.rollout import CompletedEpisodes, EnvRunner, init_runner, mean_completed, step_envs
from rljax.core.training import all_finite, guarded_update


@config_dataclass
class Config(RolloutCounts):
    """Q-learning hyperparameters. Static fields fix the program; the rest are vmappable leaves.

    Fields:
      env_id: the environment (tabular Q-learning needs a discrete observation: FrozenLake-v1).
      map_name: FrozenLake's map, "4x4" (100-step limit) or "8x8" (200-step limit).
      is_slippery: whether a move slips sideways with probability 2/3.
      total_timesteps: environment steps over the whole run, all envs together.
      num_envs: N environments stepped in lock-step.
      num_steps: steps per environment per iteration (one table update per step).
      gamma: discount factor in [0, 1].
      learning_rate: step size alpha at the start, in (0, 1].
      final_learning_rate: alpha at the end of the run (linear schedule), in [0, 1].
      start_epsilon: exploration rate of the epsilon-greedy behaviour at the start.
      end_epsilon: exploration rate after the linear decay, and of `evaluate(greedy=False)`.
      exploration_fraction: fraction of total_timesteps over which epsilon decays linearly.
      initial_q: the value every Q(s, a) starts at (Q of terminal states is never updated, and
        is never bootstrapped from, so it does not matter there).
    """

    env_id: str = static("FrozenLake-v1", "the environment (discrete observations)")
    map_name: str = static("4x4", "FrozenLake map: '4x4' or '8x8'", tuple(MAPS))
    is_slippery: bool = static(True, "slippery lake (moves slip sideways w.p. 2/3)", (True, False))
    total_timesteps: int = static(400_000, "environment steps, all envs", POSITIVE_INT)
    num_envs: int = static(16, "N environments in lock-step", POSITIVE_INT)
    num_steps: int = static(25, "steps per env per iteration", POSITIVE_INT)
    gamma: float = leaf(0.99, "discount factor", UNIT_INTERVAL)
    learning_rate: float = leaf(0.1, "alpha at the start", HALF_OPEN_UNIT)
    final_learning_rate: float = leaf(0.01, "alpha at the end (linear schedule)", UNIT_INTERVAL)
    start_epsilon: float = leaf(1.0, "epsilon at the start", UNIT_INTERVAL)
    end_epsilon: float = leaf(0.05, "epsilon after the decay", UNIT_INTERVAL)
    exploration_fraction: float = leaf(
        0.5, "fraction of the run over which epsilon decays", HALF_OPEN_UNIT
    )
    initial_q: float = leaf(0.0, "initial value of every Q(s, a)", FINITE)

    ALGORITHM = "Q-learning"
    ACTION_SPACES = ("Discrete",)  # a table row per state, a column per action
    OBSERVATION_SPACES = ("Discrete",)  # the state indexes the table
    ENV_IDS = ("FrozenLake-v1",)  # the env must also give its number of states (env_params)

    def __post_init__(self) -> None:
        check_env_id(self)
        check_choice(self, "env_id", self.ENV_IDS)
        check_rollout_counts(self)


@struct.dataclass
class TrainState:
    """Everything a run needs to continue bit-identically."""

    q_table: jax.Array  # float [S, A]
    runner: EnvRunner  # N environments, their observations and episode trackers
    rng: jax.Array  # typed key; split once per iteration
    iteration: jax.Array  # int32 []: iterations done so far
    diverged: jax.Array  # bool []: a non-finite Q value was seen; the table stopped updating
    last_return: jax.Array  # float []: mean return of the last episodes that ended
    last_length: jax.Array  # float []: their mean length

    @property
    def params(self) -> jax.Array:
        """The Q table, under the name every algorithm's TrainState uses for what it learns."""
        return self.q_table


@functools.lru_cache(maxsize=None)
def _cached_env(env_id: str, map_name: str, is_slippery: bool) -> tuple[Any, Any]:
    return make(env_id, map_name=map_name, is_slippery=is_slippery)


def make_env(config: Config) -> tuple[Any, Any]:
    """`(env, env_params)` for the config's env_id, map and slipperiness (one object per kind)."""
    return _cached_env(config.env_id, config.map_name, bool(config.is_slippery))


class Parts(NamedTuple):
    """The fixed, non-pytree pieces a config builds: the env and its parameters."""

    env: Any
    env_params: Any


def make_parts(config: Config) -> Parts:
    """The config's FrozenLake (`make_env`)."""
    return Parts(*make_env(config))


def linear_schedule(start: jax.Array, end: jax.Array, fraction: jax.Array) -> jax.Array:
    """start + (end - start) * min(fraction, 1): a linear ramp that then stays at `end`."""
    return start + (end - start) * jnp.clip(fraction, 0.0, 1.0)


def epsilon_greedy(
    key: jax.Array, q_table: jax.Array, obs: jax.Array, epsilon: jax.Array
) -> jax.Array:
    """Actions int32[N] for states obs[N]: uniform with probability epsilon, else greedy.

    Greedy ties are broken uniformly at random, so a fresh table (all Q equal) does not favour
    action 0. All the randomness is one uniform draw [N, A + 2] (one PRNG call compiles
    smaller than three).
    """
    q = q_table[obs]  # [N, A]
    num_envs, num_actions = q.shape
    u = jax.random.uniform(key, (num_envs, num_actions + 2))
    explore = u[:, 0] < epsilon
    random = jnp.minimum(jnp.floor(u[:, 1] * num_actions), num_actions - 1).astype(jnp.int32)
    is_best = q == jnp.max(q, axis=-1, keepdims=True)
    greedy = jnp.argmax(jnp.where(is_best, u[:, 2:], -1.0), axis=-1)
    return jnp.where(explore, random, greedy).astype(jnp.int32)


def q_update(
    q_table: jax.Array,
    obs: jax.Array,
    action: jax.Array,
    reward: jax.Array,
    next_obs: jax.Array,
    terminated: jax.Array,
    gamma: jax.Array,
    learning_rate: jax.Array,
) -> tuple[jax.Array, jax.Array]:
    """One Q-learning update from N transitions; returns (new table [S, A], TD errors [N]).

    delta_i = R_i + gamma * (1 - terminated_i) * max_a Q(S'_i, a) - Q(S_i, A_i), then
    Q(s, a) += alpha * mean of delta_i over the i with (S_i, A_i) = (s, a). With N = 1 this is
    the notes' rule exactly; with N > 1, envs that hit the same pair share one step of size
    alpha (averaging, so no pair moves by more than alpha times its largest error). A
    truncated transition bootstraps from S' = the state reached before the auto-reset. The sum
    is a one-hot reduction, not a scatter-add, so it is deterministic on every backend.
    """
    num_states, num_actions = q_table.shape
    bootstrap = jnp.where(terminated, 0.0, jnp.max(q_table[next_obs], axis=-1))
    td_error = reward + gamma * bootstrap - q_table[obs, action]
    pair = jax.nn.one_hot(obs * num_actions + action, num_states * num_actions, dtype=q_table.dtype)
    total = jnp.sum(pair * td_error[:, None], axis=0).reshape(num_states, num_actions)
    count = jnp.sum(pair, axis=0).reshape(num_states, num_actions)
    new_table = q_table + learning_rate * total / jnp.maximum(count, 1.0)
    return new_table, td_error


def init(rng: jax.Array, config: Config) -> TrainState:
    """A fresh run: Q = initial_q everywhere, N environments reset from `rng`."""
    env, env_params = make_parts(config)
    reset_key, rng = jax.random.split(rng)
    q_table = jnp.full((env_params.num_states, env.num_actions), config.initial_q, jnp.result_type(float))
    return TrainState(
        q_table=q_table,
        runner=init_runner(reset_key, env, env_params, config.num_envs),
        rng=rng,
        **algorithm.bookkeeping(),
    )


class StepCarry(NamedTuple):
    """What one step of the N envs passes to the next inside an iteration."""

    q_table: jax.Array  # float [S, A]
    runner: EnvRunner
    diverged: jax.Array  # bool []


class StepOutput(NamedTuple):
    """Per-step values an iteration summarises into its metrics (leaves [num_steps, ...])."""

    completed: CompletedEpisodes  # episodes that ended at this step, leaves [N]
    td_error_abs: jax.Array  # float []: mean |TD error| over the N updates
    epsilon: jax.Array  # float []: exploration rate used at this step
    learning_rate: jax.Array  # float []: alpha used at this step


def iterate(state: TrainState, config: Config, parts: Parts) -> tuple[TrainState, dict[str, jax.Array]]:
    """`num_steps` lock-step steps of the N envs, each followed by a table update; returns the
    new state and this iteration's scalar metrics."""
    env, env_params = parts.env, parts.env_params
    keys = jax.random.split(state.rng, config.num_steps + 1)
    rng, step_keys = keys[0], keys[1:]
    first_step = state.iteration * config.num_steps  # steps per env before this iteration

    def one_step(carry: StepCarry, inputs: tuple[jax.Array, jax.Array]):
        step_key, step_index = inputs
        act_key, env_key = jax.random.split(step_key)
        # Fraction of the run done, measured in env steps (all envs) before this step.
        steps_before = step_index.astype(jnp.result_type(float)) * config.num_envs
        done_fraction = steps_before / config.total_timesteps
        epsilon = linear_schedule(
            config.start_epsilon, config.end_epsilon, done_fraction / config.exploration_fraction
        )
        learning_rate = linear_schedule(
            config.learning_rate, config.final_learning_rate, done_fraction
        )
        action = epsilon_greedy(act_key, carry.q_table, carry.runner.obs, epsilon)
        runner, transition, completed = step_envs(env_key, carry.runner, action, env, env_params)
        new_table, td_error = q_update(
            carry.q_table,
            transition.obs,
            transition.action,
            transition.reward,
            transition.next_obs,
            transition.terminated,
            config.gamma,
            learning_rate,
        )
        q_table, diverged = guarded_update(
            carry.diverged, all_finite(new_table), new_table, carry.q_table
        )
        output = StepOutput(completed, jnp.mean(jnp.abs(td_error)), epsilon, learning_rate)
        return StepCarry(q_table, runner, diverged), output

    step_indices = first_step + jnp.arange(config.num_steps, dtype=jnp.int32)
    carry, steps = jax.lax.scan(
        one_step,
        StepCarry(state.q_table, state.runner, state.diverged),
        (step_keys, step_indices),
    )
    episode_return, episode_length = mean_completed(steps.completed, state.last_return, state.last_length)
    iteration = state.iteration + 1
    new_state = state.replace(
        q_table=carry.q_table,
        runner=carry.runner,
        rng=rng,
        iteration=iteration,
        diverged=carry.diverged,
        last_return=episode_return,
        last_length=episode_length,
    )
    metrics = {
        "env_steps": iteration * config.steps_per_iteration,
        "episode_return": episode_return,
        "episode_length": episode_length,
        "diverged": carry.diverged,
        "td_error": jnp.mean(steps.td_error_abs),
        "epsilon": steps.epsilon[-1],
        "learning_rate": steps.learning_rate[-1],
        "max_q": jnp.max(carry.q_table),
    }
    return new_state, metrics


def run(
    state: TrainState,
    config: Config,
    num_iterations: int,
    progress: Callable[[dict[str, jax.Array]], Any] | None = None,
) -> tuple[TrainState, dict[str, jax.Array]]:
    """`num_iterations` iterations as one `lax.scan`; metrics have leading axis [num_iterations].

    Keys come from `state.rng` and schedules from `state.iteration`, so two chunks give bitwise
    the result of one call. `progress`, if given, receives the scalar metrics of about 100
    evenly spaced iterations per call (per member under vmap) through `jax.debug.callback`; it
    does not change results, but keeps the program out of the persistent compilation cache.
    """
    return algorithm.run_iterations(iterate, make_parts(config), state, config, num_iterations, progress)


def train(
    rng: jax.Array,
    config: Config,
    progress: Callable[[dict[str, jax.Array]], Any] | None = None,
) -> tuple[TrainState, dict[str, jax.Array]]:
    """A whole run: `run(init(rng, config), config, config.num_iterations, progress)`."""
    return algorithm.train(init, run, rng, config, progress)


def greedy_policy(q_table: jax.Array) -> jax.Array:
    """int32[S]: argmax_a Q(s, a) (the first maximiser on ties)."""
    return greedy_action(q_table)


def act(config: Config, state: TrainState, obs: jax.Array, key: jax.Array, greedy: bool = True) -> jax.Array:
    """Actions int32[N] for states obs[N]: argmax Q (first maximiser), or eps-greedy (end_epsilon)."""
    if greedy:
        return greedy_policy(state.q_table)[obs]
    return epsilon_greedy(key, state.q_table, obs, config.end_epsilon)


def evaluate(
    key: jax.Array,
    config: Config,
    state: TrainState,
    num_episodes: int = 100,
    greedy: bool = True,
) -> jax.Array:
    """Undiscounted returns float[num_episodes] (on FrozenLake: 1 = reached the goal).

    greedy=True acts by argmax Q (first maximiser on ties); greedy=False is epsilon-greedy with
    `config.end_epsilon`. Jittable and vmappable over states.
    """
    return algorithm.evaluate(act, make_parts(config), key, config, state, num_episodes, greedy=greedy)


PRESETS = presets.for_algorithm("q_learning")
"""Tuned Configs per environment (`tuned`), from `rljax.algos.presets`."""


def tuned(env_id: str, **overrides: Any) -> Config:
    """The Config tuned for `env_id` (PRESETS), with `overrides` applied to its fields.

    ValueError if `env_id` has no preset (the message lists those that have one).
    """
    return presets.tuned(Config, "q_learning", env_id, overrides)


# The exact solution the learned table is checked against (tests, benchmarks/q_learning.py).


def bellman_backup(env_params: Any, values: jax.Array, gamma: jax.Array) -> jax.Array:
    """Q float[S, A] = sum_k P[s,a,k] (R[s,a,k] + gamma (1 - terminal[s,a,k]) V[next[s,a,k]])."""
    next_values = jnp.where(
        env_params.transition_terminal, 0.0, values[env_params.transition_next_state]
    )
    return jnp.sum(
        env_params.transition_probs * (env_params.transition_reward + gamma * next_values),
        axis=-1,
    )


def value_iteration(
    env_params: Any, gamma: float | jax.Array, tol: float = 1e-7, max_iterations: int = 100_000
) -> jax.Array:
    """The optimal Q* float[S, A] from the transition arrays in `env_params`.

    Iterates Q <- bellman_backup(max_a Q) from Q = 0 until max |change| <= tol or
    `max_iterations` sweeps (Q of terminal states is 0: their value is never bootstrapped).
    With gamma < 1 the error is at most tol * gamma / (1 - gamma). Jittable.
    """
    num_states, num_actions = env_params.transition_probs.shape[:2]
    dtype = env_params.transition_probs.dtype

    def not_done(carry):
        _, change, sweeps = carry
        return (change > tol) & (sweeps < max_iterations)

    def sweep(carry):
        q, _, sweeps = carry
        new_q = bellman_backup(env_params, jnp.max(q, axis=-1), gamma)
        return new_q, jnp.max(jnp.abs(new_q - q)), sweeps + 1

    start = (jnp.zeros((num_states, num_actions), dtype), jnp.array(jnp.inf, dtype), 0)
    q, _, _ = jax.lax.while_loop(not_done, sweep, start)
    return q


def policy_success_probability(
    env_params: Any, policy: jax.Array, horizon: int | None = None
) -> jax.Array:
    """float[S]: expected undiscounted return within `horizon` steps from each state under
    the deterministic `policy` int32[S] (on FrozenLake, the probability of reaching the goal
    before the time limit). `horizon` defaults to `env_params.max_steps_in_episode`.

    Exact finite-horizon evaluation: V_0 = 0, V_{h+1}(s) = backup(V_h)(s, policy(s)).
    """
    if horizon is None:
        horizon = int(env_params.max_steps_in_episode)
    states = jnp.arange(policy.shape[0])

    def step(values, _):
        return bellman_backup(env_params, values, 1.0)[states, policy], None

    values, _ = jax.lax.scan(step, jnp.zeros(policy.shape, env_params.transition_probs.dtype),
                             None, length=horizon)
    return values


def optimal_success_probability(env_params: Any, horizon: int | None = None) -> jax.Array:
    """float[S]: the best expected undiscounted return within `horizon` steps from each state
    (finite-horizon value iteration; the best policy may depend on the steps left, so this is
    an upper bound for any stationary policy)."""
    if horizon is None:
        horizon = int(env_params.max_steps_in_episode)

    def step(values, _):
        return jnp.max(bellman_backup(env_params, values, 1.0), axis=-1), None

    values, _ = jax.lax.scan(
        step, jnp.zeros(env_params.transition_probs.shape[0], env_params.transition_probs.dtype),
        None, length=horizon,
    )
    return values
