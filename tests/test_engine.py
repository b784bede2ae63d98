"""The engine's rules: how members lie on devices, how they are batched and padded, keys as raw
data, and one compile per program and process."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding, SingleDeviceSharding

from rljax.runtime import engine
from tests.tiny import tiny_config


def test_an_unpadded_layout_uses_the_most_devices_that_divide_the_members():
    devices = jax.devices()
    for num_members in range(1, 9):
        layout = engine.member_layout(num_members)
        assert num_members % len(layout.devices) == 0 and layout.padded == num_members
        assert list(layout.devices) == devices[:len(layout.devices)]
        assert len(layout.devices) == max(d for d in range(1, len(devices) + 1) if num_members % d == 0)
        # one device: the arrays stay where jax puts them
        assert (layout.sharding is None) == (len(layout.devices) == 1)


def test_a_padded_layout_uses_every_device_as_a_mesh_and_rounds_the_members_up():
    devices = jax.devices()
    for num_members in range(1, 9):
        layout = engine.member_layout(num_members, pad=True)
        assert list(layout.devices) == devices
        assert layout.padded % len(devices) == 0
        assert layout.padded - len(devices) < num_members <= layout.padded
        assert isinstance(layout.sharding, NamedSharding)
        assert layout.sharding.mesh.axis_names == (engine.MEMBER_AXIS,)


def test_a_named_device_holds_the_whole_program():
    device = jax.devices()[-1]
    layout = engine.member_layout(3, [device])
    assert layout.devices == (device,) and layout.sharding == SingleDeviceSharding(device)
    placed = engine.place(np.arange(3), layout)
    assert placed.committed and placed.devices() == {device}


def test_padding_repeats_the_last_member_and_gather_trims_it_away():
    layout = engine.Layout(devices=tuple(jax.devices()[:1]), num_members=3, padded=5, sharding=None)
    padded = engine.pad_members({"x": jnp.arange(3), "y": jnp.ones((3, 2))}, layout)
    assert padded["x"].tolist() == [0, 1, 2, 2, 2] and padded["y"].shape == (5, 2)
    gathered = engine.gather(padded, layout)
    assert gathered["x"].tolist() == [0, 1, 2] and gathered["y"].shape == (3, 2)


def test_members_share_pair_or_cross_the_configs():
    members, configs = jnp.arange(3.0), jnp.array([10.0, 100.0])
    times = lambda m, c: m * c  # noqa: E731
    assert engine.vmap_members(times, "shared")(members, 2.0).tolist() == [0, 2, 4]
    assert engine.vmap_members(times, "paired")(members, members).tolist() == [0, 1, 4]
    crossed = engine.vmap_members(times, "crossed")(members, configs)  # [configs, members]
    assert crossed.tolist() == [[0, 10, 20], [0, 100, 200]]


def test_keys_survive_the_trip_through_raw_data():
    keys = jax.random.split(jax.random.key(7), 3)
    leaves = [keys, jnp.arange(3)]
    raw = engine.to_raw(leaves)
    assert not jax.dtypes.issubdtype(raw[0].dtype, jax.dtypes.prng_key)
    back = engine.to_keys(raw, engine.key_impls(leaves))
    assert jax.random.key_impl(back[0]) == jax.random.key_impl(keys)
    np.testing.assert_array_equal(jax.random.key_data(back[0]), jax.random.key_data(keys))
    assert back[1] is raw[1]


def test_a_chunk_program_is_compiled_once_per_process():
    from rljax.algos import q_learning

    config = tiny_config("q_learning")
    keys = jax.random.split(jax.random.key(0), 2)
    _, first, _, _ = engine.train_seeds(q_learning, config, keys, target_chunks=1)
    _, again, compile_s, _ = engine.train_seeds(q_learning, config, keys, target_chunks=1)
    assert compile_s == 0.0  # the program table held it
    chex.assert_trees_all_equal(first, again)
