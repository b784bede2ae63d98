"""Every algorithm's `train` is one program per config structure: new keys and new values of
every leaf field reuse it, a changed static field traces it again (the control that shows the
trace counter would see a retrace)."""

from __future__ import annotations

import dataclasses

import chex
import jax
import numpy as np
import pytest

from rljax import algos
from rljax.algos import registry
from tests.tiny import TINY, tiny_config


def _moved(value):
    """Another valid value of a leaf: halved (every leaf rule holds for half a valid value:
    positive, unit-interval, finite), 0.5 for a zero, an int one larger, a bool flipped."""
    if isinstance(value, (bool, np.bool_)):
        return not value
    if isinstance(value, int):
        return value + 1
    return value * 0.5 if value else 0.5


def test_every_algorithm_has_a_tiny_config():
    assert set(registry.algorithm_names()) <= set(TINY), "add the new algorithm to tests/tiny.py"


@pytest.mark.parametrize("name", registry.algorithm_names())
def test_new_keys_and_leaf_values_reuse_the_program_and_a_static_change_traces_again(name):
    module = algos.get(name)
    config = tiny_config(name)
    assert config.leaf_fields, f"{name} has no vmappable fields"
    moved = dataclasses.replace(config, **{field: _moved(getattr(config, field))
                                           for field in config.leaf_fields})
    unmoved = [f for f in config.leaf_fields if getattr(moved, f) == getattr(config, f)]
    assert not unmoved, unmoved
    traced = jax.jit(chex.assert_max_traces(module.train, n=1))
    try:
        traced.lower(jax.random.key(0), config)
        traced.lower(jax.random.key(1), moved)  # raises on a second trace
        fewer_envs = dataclasses.replace(config, num_envs=1)
        with pytest.raises(AssertionError, match="trace"):
            traced.lower(jax.random.key(0), fewer_envs)
    finally:
        chex.clear_trace_counter()
