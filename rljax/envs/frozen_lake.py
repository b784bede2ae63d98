"""FrozenLake-v1 as a pure JAX function over Gymnasium's transition table (toy_text/frozen_lake.py).

The whole MDP lives in `EnvParams` as arrays: `step` samples from the table `P[s, a]`, and planning
code (`rljax.algos.q_learning.value_iteration`) reads the same arrays.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rljax.envs._common import DiscreteEnvironment, float_dtype
from rljax.envs._gymnax import environment, spaces

# Tile codes of `EnvParams.desc`.
START, FROZEN, HOLE, GOAL = 0, 1, 2, 3
_TILE_CODES = {"S": START, "F": FROZEN, "H": HOLE, "G": GOAL}

# Actions, as Gymnasium numbers them.
LEFT, DOWN, RIGHT, UP = 0, 1, 2, 3

MAPS: dict[str, tuple[str, ...]] = {
    "4x4": ("SFFF", "FHFH", "FFFH", "HFFG"),
    "8x8": (
        "SFFFFFFF",
        "FFFFFFFF",
        "FFFHFFFF",
        "FFFFFHFF",
        "FFFHFFFF",
        "FHHFFFHF",
        "FHFFHFHF",
        "FFFHFFFG",
    ),
}

# Gymnasium's TimeLimit: max_episode_steps of FrozenLake-v1 (4x4) and FrozenLake8x8-v1.
MAX_STEPS: dict[str, int] = {"4x4": 100, "8x8": 200}

# Entries per (state, action) in the table: a slippery move has three outcomes.
NUM_OUTCOMES = 3


@struct.dataclass
class EnvState(environment.EnvState):
    """`pos` = row * ncol + col of the player (int32); `time` counts steps (int32)."""

    pos: jax.Array
    time: jax.Array


@dataclasses.dataclass(frozen=True)
class TransitionTable:
    """Gymnasium's `P[s][a]` as numpy arrays [S, A, K] (K = 3 outcomes; unused ones have p = 0).

    Entry k of `P[s][a]` in Gymnasium is `(probs[s, a, k], next_state[s, a, k], reward[s, a, k],
    terminal[s, a, k])` for `k < len(P[s][a])`; the remaining entries repeat entry 0 with
    probability 0, so every (s, a) has the same K and sampling never picks them.
    """

    probs: np.ndarray  # float64 [S, A, K]
    next_state: np.ndarray  # int32 [S, A, K]
    reward: np.ndarray  # float64 [S, A, K]
    terminal: np.ndarray  # bool [S, A, K]
    num_entries: np.ndarray  # int32 [S, A]: len(P[s][a]) in Gymnasium (1 or 3)


def encode_map(desc: Sequence[str]) -> np.ndarray:
    """The map as int32[nrow, ncol] tile codes (S=0, F=1, H=2, G=3); ValueError on bad maps."""
    rows = [str(row) for row in desc]
    if not rows or any(len(row) != len(rows[0]) for row in rows) or not rows[0]:
        raise ValueError(f"FrozenLake: desc must be non-empty rows of equal length, got {desc!r}")
    bad = sorted({c for row in rows for c in row} - set(_TILE_CODES))
    if bad:
        raise ValueError(f"FrozenLake: desc has unknown tiles {bad}; allowed tiles are S, F, H, G")
    if not any("S" in row for row in rows):
        raise ValueError("FrozenLake: desc needs at least one start tile 'S'")
    return np.array([[_TILE_CODES[c] for c in row] for row in rows], np.int32)


def _move(row: int, col: int, action: int, nrow: int, ncol: int) -> tuple[int, int]:
    """The cell one step in `action`'s direction, staying inside the grid."""
    if action == LEFT:
        return row, max(col - 1, 0)
    if action == DOWN:
        return min(row + 1, nrow - 1), col
    if action == RIGHT:
        return row, min(col + 1, ncol - 1)
    return max(row - 1, 0), col


def build_table(
    desc: np.ndarray,
    is_slippery: bool,
    success_rate: float = 1.0 / 3.0,
    reward_schedule: tuple[float, float, float] = (1.0, 0.0, 0.0),
) -> TransitionTable:
    """Gymnasium's transition table for the map `desc` (int codes), in float64 numpy.

    From a hole or the goal every action stays put: (1.0, s, 0, True). Elsewhere a slippery
    move goes to the directions (a - 1) % 4, a, (a + 1) % 4 with probabilities
    (1 - success_rate) / 2, success_rate, (1 - success_rate) / 2 (in that order, as Gymnasium
    lists them); a non-slippery move goes to a with probability 1. Entering G gives
    reward_schedule[0] and terminates, entering H gives reward_schedule[1] and terminates,
    entering F or S gives reward_schedule[2].
    """
    nrow, ncol = desc.shape
    num_states, num_actions = nrow * ncol, 4
    shape = (num_states, num_actions, NUM_OUTCOMES)
    probs = np.zeros(shape, np.float64)
    next_state = np.zeros(shape, np.int32)
    reward = np.zeros(shape, np.float64)
    terminal = np.zeros(shape, bool)
    num_entries = np.zeros((num_states, num_actions), np.int32)
    fail_rate = (1.0 - success_rate) / 2.0
    tile_reward = {GOAL: reward_schedule[0], HOLE: reward_schedule[1]}

    for row in range(nrow):
        for col in range(ncol):
            s = row * ncol + col
            for a in range(num_actions):
                if desc[row, col] in (HOLE, GOAL):
                    entries = [(1.0, s, 0.0, True)]
                else:
                    directions = [(a - 1) % 4, a, (a + 1) % 4] if is_slippery else [a]
                    entries = []
                    for b in directions:
                        new_row, new_col = _move(row, col, b, nrow, ncol)
                        tile = int(desc[new_row, new_col])
                        if not is_slippery:
                            p = 1.0
                        else:
                            p = success_rate if b == a else fail_rate
                        entries.append(
                            (
                                p,
                                new_row * ncol + new_col,
                                tile_reward.get(tile, reward_schedule[2]),
                                tile in (HOLE, GOAL),
                            )
                        )
                num_entries[s, a] = len(entries)
                padded = entries + [(0.0, *entries[0][1:])] * (NUM_OUTCOMES - len(entries))
                for k, (p, s_next, r, done) in enumerate(padded):
                    probs[s, a, k], next_state[s, a, k] = p, s_next
                    reward[s, a, k], terminal[s, a, k] = r, done
    return TransitionTable(probs, next_state, reward, terminal, num_entries)


@struct.dataclass(kw_only=True)
class EnvParams(environment.EnvParams):
    """The map, its transition table as arrays (for stepping and for planning), the step limit.

    S = nrow * ncol states, A = 4 actions, K = 3 outcomes per (state, action). Build it with
    `make_params(...)` (or take `env.default_params`); every field is an array leaf, so params
    of maps of the same size can be stacked and vmapped.
    """

    max_steps_in_episode: int = 100
    desc: jax.Array  # int32 [nrow, ncol]: S=0, F=1, H=2, G=3
    is_slippery: jax.Array  # bool []: how the table was built (stepping reads only the table)
    transition_probs: jax.Array  # float [S, A, K]
    transition_next_state: jax.Array  # int32 [S, A, K]
    transition_reward: jax.Array  # float [S, A, K]
    transition_terminal: jax.Array  # bool [S, A, K]: the outcome ends the episode
    initial_state_probs: jax.Array  # float [S]: uniform over the S tiles

    @property
    def num_states(self) -> int:
        """S = nrow * ncol (static: read from the array shape)."""
        return int(self.desc.shape[-2] * self.desc.shape[-1])


def make_params(
    map_name: str = "4x4",
    is_slippery: bool = True,
    desc: Sequence[str] | None = None,
    success_rate: float = 1.0 / 3.0,
    reward_schedule: tuple[float, float, float] = (1.0, 0.0, 0.0),
    max_steps_in_episode: int | None = None,
) -> EnvParams:
    """EnvParams for a Gymnasium map (`map_name` "4x4" or "8x8", or a custom `desc`).

    `max_steps_in_episode` defaults to Gymnasium's registered limits: 100 for "4x4" (and custom
    maps), 200 for "8x8" (as FrozenLake8x8-v1). Raises ValueError naming a bad argument.
    """
    if desc is None:
        if map_name not in MAPS:
            raise ValueError(
                f"FrozenLake: map_name = {map_name!r} is invalid: allowed values are "
                + ", ".join(repr(m) for m in MAPS)
                + " (or pass desc=[...] rows of S/F/H/G)"
            )
        desc = MAPS[map_name]
        default_steps = MAX_STEPS[map_name]
    else:
        default_steps = MAX_STEPS["4x4"]
    if not isinstance(is_slippery, (bool, np.bool_)):
        raise ValueError(f"FrozenLake: is_slippery = {is_slippery!r} is invalid: must be a bool")
    if not 0.0 <= float(success_rate) <= 1.0:
        raise ValueError(
            f"FrozenLake: success_rate = {success_rate!r} is invalid: must be in [0, 1]"
        )
    if max_steps_in_episode is None:
        max_steps_in_episode = default_steps
    if (
        isinstance(max_steps_in_episode, bool)
        or not isinstance(max_steps_in_episode, (int, np.integer))
        or max_steps_in_episode <= 0
    ):
        raise ValueError(
            f"FrozenLake: max_steps_in_episode = {max_steps_in_episode!r} is invalid: "
            "must be a positive integer"
        )
    codes = encode_map(desc)
    table = build_table(codes, bool(is_slippery), float(success_rate), tuple(reward_schedule))
    start = (codes == START).astype(np.float64).ravel()
    dtype = float_dtype()
    # Concrete arrays even when the env is made inside a traced function (no tracer leaks).
    with jax.ensure_compile_time_eval():
        return EnvParams(
            max_steps_in_episode=int(max_steps_in_episode),
            desc=jnp.asarray(codes),
            is_slippery=jnp.asarray(bool(is_slippery)),
            transition_probs=jnp.asarray(table.probs, dtype),
            transition_next_state=jnp.asarray(table.next_state),
            transition_reward=jnp.asarray(table.reward, dtype),
            transition_terminal=jnp.asarray(table.terminal),
            initial_state_probs=jnp.asarray(start / start.sum(), dtype),
        )


def inverse_cdf_index(u: jax.Array, probs: jax.Array) -> jax.Array:
    """The index k of `probs` [K] that the uniform number `u` in [0, 1) selects (int32).

    Gymnasium's `categorical_sample` rule: the first k with cumsum(probs)[k] > u, so
    zero-probability entries are never picked. Where rounding leaves cumsum[-1] <= u, the last
    positive entry is picked (Gymnasium would pick entry 0).
    """
    cdf = jnp.cumsum(probs)
    last_positive = probs.shape[-1] - 1 - jnp.argmax(probs[::-1] > 0)
    return jnp.minimum(jnp.sum(cdf <= u), last_positive).astype(jnp.int32)


def _sample_index(key: jax.Array, probs: jax.Array) -> jax.Array:
    """A random index of `probs` [K] by the inverse-CDF rule of `inverse_cdf_index`."""
    return inverse_cdf_index(jax.random.uniform(key, (), probs.dtype), probs)


class FrozenLake(DiscreteEnvironment):
    """FrozenLake-v1: walk from S to G on a grid without falling into a hole H.

    Actions: 0 left, 1 down, 2 right, 3 up. Observation: the state index
    `row * ncol + col` as an int32 scalar (Gymnasium's `Discrete(nrow * ncol)`); a network
    would one-hot it, `jax.nn.one_hot(obs, env.num_states)` -> float[S]. Reward 1 on entering
    G, else 0 (Gymnasium's default reward_schedule). Terminated on entering H or G; truncated
    at `max_steps_in_episode` (100 for 4x4, 200 for 8x8; both flags can be True). On the
    slippery lake a move goes in the intended direction with probability 1/3 and in each
    perpendicular direction with probability 1/3.

    `FrozenLake(map_name="8x8", is_slippery=False)` (or `rljax.make("FrozenLake-v1", ...)` with
    the same keywords) picks the map; see `make_params` for `desc`, `success_rate`,
    `reward_schedule` and `max_steps_in_episode`. The env's `default_params` carry the map, so
    keep the env and its params together (as `rljax.make` returns them).
    """

    def __init__(
        self,
        map_name: str = "4x4",
        is_slippery: bool = True,
        desc: Sequence[str] | None = None,
        success_rate: float = 1.0 / 3.0,
        reward_schedule: tuple[float, float, float] = (1.0, 0.0, 0.0),
        max_steps_in_episode: int | None = None,
    ) -> None:
        super().__init__()
        self._params = make_params(
            map_name, is_slippery, desc, success_rate, reward_schedule, max_steps_in_episode
        )
        self.num_states = self._params.num_states
        self.obs_shape = ()

    @property
    def default_params(self) -> EnvParams:
        return self._params

    def step_env(
        self, key: jax.Array, state: EnvState, action: Any, params: EnvParams
    ) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, dict[str, Any]]:
        """Sample one outcome of P[pos, action]; returns (obs, state, reward, terminated, info)."""
        action = self.clip_action(action)
        probs = params.transition_probs[state.pos, action]
        k = _sample_index(key, probs)
        new_state = EnvState(
            pos=params.transition_next_state[state.pos, action, k].astype(jnp.int32),
            time=state.time + 1,
        )
        reward = params.transition_reward[state.pos, action, k].astype(float_dtype())
        terminated = params.transition_terminal[state.pos, action, k]
        obs, new_state = self._apply_transition_gradient_policy(self.get_obs(new_state), new_state)
        return obs, new_state, reward, terminated, {"prob": probs[k]}

    def reset_env(self, key: jax.Array, params: EnvParams) -> tuple[jax.Array, EnvState]:
        """Start on an S tile (uniformly among them; the standard maps have one, state 0)."""
        state = EnvState(
            pos=_sample_index(key, params.initial_state_probs),
            time=jnp.zeros((), jnp.int32),
        )
        return self.get_obs(state), state

    def get_obs(self, state: EnvState, params: Any = None, key: Any = None) -> jax.Array:
        """The state index, int32 scalar."""
        return state.pos.astype(jnp.int32)

    def is_terminated(self, state: EnvState, params: EnvParams) -> jax.Array:
        """The player stands in a hole or on the goal."""
        tile = params.desc.reshape(-1)[state.pos]
        return (tile == HOLE) | (tile == GOAL)

    @property
    def name(self) -> str:
        return "FrozenLake-v1"

    @property
    def num_actions(self) -> int:
        return 4

    def action_space(self, params: EnvParams | None = None) -> spaces.Discrete:
        return spaces.Discrete(4)

    def observation_space(self, params: EnvParams | None = None) -> spaces.Discrete:
        params = params or self.default_params
        return spaces.Discrete(params.num_states)

    def state_space(self, params: EnvParams | None = None) -> spaces.Dict:
        params = params or self.default_params
        return spaces.Dict(
            {
                "pos": spaces.Discrete(params.num_states),
                "time": spaces.Discrete(params.max_steps_in_episode),
            }
        )
