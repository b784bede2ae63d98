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


def experience_from_transition(transition: Any) -> Experience:
    """The `Experience` fields of a `rljax.rollout.Transition` (any leading shape)."""
    return Experience(
        obs=transition.obs,
        action=transition.action,
        reward=transition.reward,
        terminated=transition.terminated,
        next_obs=transition.next_obs,
    )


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


def indices_from_bits(bits: jax.Array, size: jax.Array) -> jax.Array:
    """Slot indices int32[B] in [0, max(size, 1)) from uint32 words: bits mod size.

    Uniform up to a relative bias below size / 2**32 (2.3e-4 for a million slots).
    """
    span = jnp.maximum(size, 1).astype(jnp.uint32)
    return (bits % span).astype(jnp.int32)


def sample_at(buffer: ReplayBuffer, indices: jax.Array) -> Any:
    """The items at slot `indices` int[B] (clipped into the capacity); leaves [B, ...]."""
    # mode="clip": jnp.take's default ("fill") masks every gathered row against the bounds
    return jax.tree.map(lambda x: jnp.take(x, indices, axis=0, mode="clip"), buffer.storage)

