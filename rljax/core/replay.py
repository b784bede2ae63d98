"""A fixed-capacity circular replay buffer as a pytree: jittable, vmappable, lives in a scan carry.

Our own short module rather than flashbax (0.1.3 on PyPI). What DQN needs is about sixty lines
(write N rows at a wrapping position, draw uniform indices below the fill level). flashbax 0.1.3
does install beside jax 0.9.2 (checked in a separate venv), but it adds tensorstore and its
own dependency pins to ours, and its flat buffer pairs each stored step with the *following*
one as "next observation": after an auto-reset that is the new episode's first observation, not
the `final_observation` a truncated step must bootstrap from (PureJaxRL's DQN, built on it,
stores only `done` and so treats every truncation as a termination). Storing `next_obs` in the
slot itself keeps truncation and termination apart without any pairing logic.

Shapes: C = capacity, N = transitions added per call, B = sample batch size.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import flax.struct
import jax
import jax.numpy as jnp


class Experience(NamedTuple):
    """What one slot keeps: enough for r + gamma * (1 - terminated) * max_a Q(next_obs, a)."""

    obs: jax.Array  # [..., *obs_shape] observation the action was chosen in
    action: jax.Array  # [...] int32
    reward: jax.Array  # [...] float
    terminated: jax.Array  # [...] bool: a true end, no bootstrap (a truncation is not one)
    next_obs: jax.Array  # [..., *obs_shape] the real next obs (final_observation at a reset)
    # [...] bool: the episode ended here (terminated or truncated), for n-step windows; None (no
    # leaf, nothing stored) where only one-step targets are taken
    done: jax.Array | None = None


def experience_from_transition(transition: Any, keep_done: bool = False) -> Experience:
    """The `Experience` fields of a `rljax.core.rollout.Transition` (any leading shape).

    keep_done: also store `done` = terminated | truncated, which `n_step_at` needs.
    """
    return Experience(
        obs=transition.obs,
        action=transition.action,
        reward=transition.reward,
        terminated=transition.terminated,
        next_obs=transition.next_obs,
        done=jnp.logical_or(transition.terminated, transition.truncated) if keep_done else None,
    )


class NStepExperience(NamedTuple):
    """A batch of n-step transitions: y = reward + discount * max_a Q(next_obs, a)."""

    obs: jax.Array  # [B, *obs_shape] the observation the first action was chosen in
    action: jax.Array  # [B] int32: that action
    reward: jax.Array  # [B] float: sum over the window of gamma^k r_k
    discount: jax.Array  # [B] float: gamma^k after k steps, 0 where the window ends terminated
    next_obs: jax.Array  # [B, *obs_shape] the real observation after the window's last step


@flax.struct.dataclass
class ReplayBuffer:
    """Storage with leaves [C, ...], the next write position and the number of filled slots."""

    storage: Any  # pytree, each leaf [C, ...]
    position: jax.Array  # int32[]: the slot the next added item goes to
    size: jax.Array  # int32[]: filled slots, min(items added so far, C)

    @property
    def capacity(self) -> int:
        """C, the number of slots (static: read from the storage shape)."""
        return jax.tree.leaves(self.storage)[0].shape[0]


def init(example: Any, capacity: int) -> ReplayBuffer:
    """An empty buffer of `capacity` slots shaped like `example` (one item, no leading axis)."""
    if not isinstance(capacity, int) or capacity <= 0:
        raise ValueError(f"capacity = {capacity!r} is invalid: must be a positive integer")
    storage = jax.tree.map(
        lambda x: jnp.zeros((capacity, *jnp.shape(x)), jnp.asarray(x).dtype), example
    )
    return ReplayBuffer(
        storage=storage, position=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32)
    )


def add(buffer: ReplayBuffer, items: Any) -> ReplayBuffer:
    """Write N items (leaves [N, ...]) at the current position, wrapping around; oldest go first.

    N must not exceed the capacity. When N divides C the write is one contiguous slice
    (`dynamic_update_slice`, in place inside a scan); otherwise a scatter at wrapped indices.
    The slice path assumes every `add` to this buffer uses the same N (as a training loop does),
    so the position stays a multiple of N.
    """
    capacity = buffer.capacity
    num_items = jax.tree.leaves(items)[0].shape[0]
    if num_items > capacity:
        raise ValueError(f"cannot add {num_items} items to a buffer of capacity {capacity}")
    if capacity % num_items == 0:
        # position is always a multiple of N here, so the slice never crosses the end. The
        # _in_dim form gives the other axes' zero starts the position's dtype (Python zeros
        # would be int64 under x64 beside the int32 position, which dynamic_update_slice refuses).
        def write(slot_array, item_array):
            update = item_array.astype(slot_array.dtype)
            return jax.lax.dynamic_update_slice_in_dim(slot_array, update, buffer.position, axis=0)

    else:
        indices = (buffer.position + jnp.arange(num_items, dtype=jnp.int32)) % capacity

        def write(slot_array, item_array):
            return slot_array.at[indices].set(item_array.astype(slot_array.dtype))

    storage = jax.tree.map(write, buffer.storage, items)
    return ReplayBuffer(
        storage=storage,
        position=((buffer.position + num_items) % capacity).astype(jnp.int32),
        size=jnp.minimum(buffer.size + num_items, capacity).astype(jnp.int32),
    )


def sample(buffer: ReplayBuffer, key: jax.Array, batch_size: int) -> Any:
    """B items drawn uniformly, with replacement, from the filled slots; leaves [B, ...].

    The buffer must hold at least one item (an empty buffer returns slot 0's zeros).
    """
    indices = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buffer.size, 1))
    return sample_at(buffer, indices)


def index_bits(key: jax.Array, batch_size: int) -> jax.Array:
    """The random words a batch of B indices is made from: uint32[B] (`indices_from_bits`).

    Drawn ahead of time (for many gradient steps at once), they leave the buffer's fill level,
    which is only known when the batch is taken, to `indices_from_bits`.
    """
    return jax.random.bits(key, (batch_size,), jnp.uint32)


def batches_bits(key: jax.Array, batch_size: int, num_batches: int) -> jax.Array:
    """uint32[num_batches, batch_size]: the random words of `num_batches` batches (one per
    gradient step) drawn from `key`; a single batch is drawn from `key` itself."""
    if num_batches == 1:
        return index_bits(key, batch_size)[None]
    return jax.vmap(lambda k: index_bits(k, batch_size))(jax.random.split(key, num_batches))


def sample_from_bits(
    buffer: ReplayBuffer, bits: jax.Array, n_step: int = 1, num_envs: int = 1, gamma: Any = 1.0
) -> Any:
    """The batch [B] that random words `bits` uint32[B] pick from what the buffer holds: the
    stored items (`n_step` 1), or `n_step_at`'s n-step experience, for a buffer filled with
    `num_envs` items per vector step, step-major."""
    indices = indices_from_bits(bits, buffer.size)
    if n_step == 1:
        return sample_at(buffer, indices)
    return n_step_at(buffer, indices, n_step, num_envs, gamma)


def indices_from_bits(bits: jax.Array, size: jax.Array) -> jax.Array:
    """Slot indices int32[B] in [0, max(size, 1)) from uint32 words: bits mod size.

    Uniform up to a relative bias below size / 2**32 (2.3e-4 for a million slots).
    """
    span = jnp.maximum(size, 1).astype(jnp.uint32)
    return (bits % span).astype(jnp.int32)


def sample_at(buffer: ReplayBuffer, indices: jax.Array) -> Any:
    """The items at slot `indices` int[B] (clipped into the capacity); leaves [B, ...]."""
    return jax.tree.map(lambda x: _take(x, indices), buffer.storage)


def _take(array: jax.Array, slots: jax.Array) -> jax.Array:
    """array[slots] along axis 0, any index shape, slots clipped into the capacity."""
    # mode="clip": jnp.take's default ("fill") masks every gathered row against the bounds
    return jnp.take(array, slots, axis=0, mode="clip")


def n_step_at(
    buffer: ReplayBuffer, indices: jax.Array, n: int, stride: int, gamma: jax.Array
) -> NStepExperience:
    """n-step transitions from slot `indices` int[B] of a buffer written `stride` items per
    step, step-major (one item per environment: an env's next step is `stride` slots on).

    The window from slot i takes k <= n steps: it ends with a step that ended the episode
    (`done`) or with the newest step its environment has stored, so it never crosses into
    another episode or into slots not yet (re)written; a window cut short is a k-step return
    with its own gamma^k bootstrap. Needs `Experience.done` stored (`keep_done=True`).
    """
    capacity = buffer.capacity
    storage = buffer.storage
    indices = indices.astype(jnp.int32)
    offsets = stride * jnp.arange(n, dtype=jnp.int32)  # [n]
    slots = (indices[:, None] + offsets[None, :]) % capacity  # [B, n]
    reward, done = _take(storage.reward, slots), _take(storage.done, slots).astype(jnp.int32)
    # how many slots were written after slot i: the window may not reach past the newest
    age = jnp.mod(buffer.position - 1 - indices, capacity)  # [B]
    stored = offsets[None, :] <= age[:, None]
    ended_before = (jnp.cumsum(done, axis=1) - done) > 0
    include = jnp.logical_and(stored, jnp.logical_not(ended_before))  # a prefix of each row
    dtype = reward.dtype
    gamma = jnp.asarray(gamma, dtype)
    powers = gamma ** jnp.arange(n, dtype=dtype)  # [n]
    window_return = jnp.sum(jnp.where(include, reward * powers, 0.0), axis=1)
    steps = jnp.sum(include, axis=1)  # [B]: k, the window's length
    last = jnp.take_along_axis(slots, (steps - 1)[:, None], axis=1)[:, 0]  # its last slot
    not_terminated = 1.0 - _take(storage.terminated, last).astype(dtype)
    return NStepExperience(
        obs=_take(storage.obs, indices),
        action=_take(storage.action, indices),
        reward=window_return,
        discount=gamma ** steps.astype(dtype) * not_terminated,
        next_obs=_take(storage.next_obs, last),
    )
