"""rljax.core.config on a toy Config: static/leaf split, validation messages, dict round trip, stack."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rljax.core import config as config_lib
from rljax.algos.registry import check_env_id
from rljax.core.config import config_dataclass, leaf, static


def _define_toy() -> type:
    """A config with every kind of field the algorithms use (built inside tests too, so that a
    mutation tester sees `config_dataclass`, `static` and `leaf` run under a test)."""

    @config_dataclass
    class Toy:
        env_id: str = static("CartPole-v1", "environment id")
        hidden: tuple = static((8, 4), "layer widths")
        steps: int = static(3, "a positive count")
        learning_rate: float = leaf(0.5, "a vmappable number")
        gamma: float = leaf(0.9)

    return Toy


Toy = _define_toy()


def test_static_and_leaf_fields_split_the_pytree():
    Toy = _define_toy()
    assert Toy.static_fields == ("env_id", "hidden", "steps")
    assert Toy.leaf_fields == ("learning_rate", "gamma")
    fields = {f.name: f for f in dataclasses.fields(Toy)}
    assert fields["steps"].metadata["doc"] == "a positive count"
    assert fields["gamma"].metadata["doc"] == ""
    toy = Toy()
    assert jax.tree.leaves(toy) == [0.5, 0.9]
    doubled = jax.tree.map(lambda x: 2 * x, toy)
    assert (doubled.learning_rate, doubled.gamma) == (1.0, 1.8)
    assert (doubled.steps, doubled.hidden) == (3, (8, 4))
    # a stacked config vmaps over its leaves only
    scaled = jax.vmap(lambda c: c.learning_rate * c.steps)(config_lib.stack([toy, doubled]))
    np.testing.assert_allclose(scaled, [1.5, 3.0])
    with pytest.raises(dataclasses.FrozenInstanceError):
        toy.steps = 4
    # a field declared without static()/leaf() is a leaf
    @config_dataclass
    class Plain:
        rate: float = 1.0
        width: int = static(2)

    assert (Plain.leaf_fields, Plain.static_fields) == (("rate",), ("width",))
    assert jax.tree.leaves(Plain()) == [1.0]
    for make, is_static in [(static, True), (leaf, False)]:
        field = make(7)
        assert (field.default, dict(field.metadata)) == (7, {"rljax_static": is_static, "doc": "", "valid": None})


def test_concrete_values_are_arrays_and_tracers_are_not():
    assert config_lib.concrete_values(True).dtype == np.bool_
    assert config_lib.concrete_values(3) == 3
    assert config_lib.concrete_values(np.float32(0.5)) == 0.5
    np.testing.assert_array_equal(config_lib.concrete_values(np.array([1, 2])), [1, 2])
    np.testing.assert_array_equal(config_lib.concrete_values(jnp.array([1.0, 2.0])), [1.0, 2.0])
    assert isinstance(config_lib.concrete_values(jnp.array(1.0)), np.ndarray)
    assert config_lib.concrete_values("tanh") is None
    assert config_lib.concrete_values(None) is None
    deleted = jnp.array([1.0, 2.0]) + 1.0
    deleted.delete()
    assert config_lib.concrete_values(deleted) is None
    seen = []
    jax.jit(lambda x: seen.append(config_lib.concrete_values(x)) or x)(1.0)
    assert seen == [None]


def test_check_raises_naming_the_config_field_value_and_rule():
    config_lib.check(Toy(), "gamma", lambda g: (g > 0) & (g <= 1), "in (0, 1]")
    with pytest.raises(ValueError) as error:
        config_lib.check(Toy(gamma=1.5), "gamma", lambda g: (g > 0) & (g <= 1), "in (0, 1]")
    assert str(error.value) == "Toy.gamma = 1.5 is invalid: in (0, 1]"
    # A stacked leaf must hold for every entry, not just for one.
    with pytest.raises(ValueError, match="Toy.gamma"):
        config_lib.check(Toy(gamma=np.array([0.5, 1.5])), "gamma", lambda g: g <= 1, "<= 1")
    config_lib.check(Toy(gamma=np.array([0.5, 1.0])), "gamma", lambda g: g <= 1, "<= 1")
    # A predicate that cannot even be evaluated on the value is a failed check.
    with pytest.raises(ValueError, match="Toy.gamma"):
        config_lib.check(Toy(gamma=np.array("x")), "gamma", lambda g: g - 1 < 0, "a number")
    # Strings and tracers are not validated.
    config_lib.check(Toy(), "env_id", lambda _: False, "never")
    jax.jit(lambda g: config_lib.check(Toy(gamma=g), "gamma", lambda _: False, "never") or g)(1.0)


def test_check_choice_lists_every_allowed_value():
    config_lib.check_choice(Toy(), "steps", (1, 3))
    with pytest.raises(ValueError) as error:
        config_lib.check_choice(Toy(), "steps", iter((1, 2)))
    assert str(error.value) == "Toy.steps = 3 is invalid: allowed values are 1, 2"
    with pytest.raises(ValueError) as error:
        config_lib.check_choice(Toy(env_id="x"), "env_id", ("a", "b"))
    assert str(error.value) == "Toy.env_id = 'x' is invalid: allowed values are 'a', 'b'"


def test_check_env_id_accepts_rljax_and_gymnax_ids_only():
    check_env_id(Toy())
    check_env_id(Toy(env_id="Acrobot-v1"))
    check_env_id(Toy(env_id="MountainCar-v0"))  # gymnax's registry
    with pytest.raises(ValueError) as error:
        check_env_id(Toy(env_id="NoSuchEnv-v0"))
    message = str(error.value)
    assert message.startswith("Toy.env_id = 'NoSuchEnv-v0' is invalid: not a known environment id")
    assert "'CartPole-v1', 'Acrobot-v1'" in message
    assert message.endswith("gymnax's registry the rest")
    with pytest.raises(ValueError, match="Toy.env_id = 3 is invalid"):
        check_env_id(Toy(env_id=3))


@pytest.mark.parametrize("value", [1, 7, np.int64(2), np.int32(5)])
def test_check_positive_int_accepts_python_and_numpy_integers(value):
    config_lib.check_positive_int(Toy(steps=value), "steps")


@pytest.mark.parametrize("value", [0, -2, True, False, 2.0, np.float32(2.0), "3", None])
def test_check_positive_int_rejects_everything_else(value):
    with pytest.raises(ValueError) as error:
        config_lib.check_positive_int(Toy(steps=value), "steps")
    assert str(error.value) == f"Toy.steps = {value!r} is invalid: must be a positive integer"


def test_check_positive_int_checks_every_name():
    config_lib.check_positive_int(Toy(), "steps")
    with pytest.raises(ValueError, match="Toy.env_id"):
        config_lib.check_positive_int(Toy(), "steps", "env_id")


@pytest.mark.parametrize("value", [(64,), (64, 64), (1, 2, 3)])
def test_check_hidden_sizes_accepts_tuples_of_positive_ints(value):
    config_lib.check_hidden_sizes(Toy(hidden=value), "hidden")


@pytest.mark.parametrize("value", [(), [64], 64, (64, 0), (0, 64), (-1,), (True,), (64.0,), None])
def test_check_hidden_sizes_rejects_everything_else(value):
    with pytest.raises(ValueError) as error:
        config_lib.check_hidden_sizes(Toy(hidden=value), "hidden")
    assert str(error.value) == (
        f"Toy.hidden = {value!r} is invalid: "
        "must be a non-empty tuple of positive integers, e.g. (64, 64)"
    )


def test_to_dict_is_json_friendly():
    toy = Toy(hidden=(2,), learning_rate=jnp.array([0.25, 0.5]), gamma=np.float64(0.5))
    assert config_lib.to_dict(toy) == {
        "env_id": "CartPole-v1", "hidden": [2], "steps": 3, "learning_rate": [0.25, 0.5],
        "gamma": 0.5,
    }
    values = config_lib.to_dict(Toy(learning_rate=np.array(0.25)))
    assert type(values["learning_rate"]) is float and type(values["hidden"]) is list
    assert type(values["gamma"]) is float and values["gamma"] == 0.9


def test_from_dict_round_trips_and_restores_tuples():
    toy = Toy(hidden=(5, 6), steps=2, gamma=0.8)
    again = config_lib.from_dict(Toy, config_lib.to_dict(toy))
    assert again == toy and type(again.hidden) is tuple
    # only a field whose default is a tuple turns a list back into a tuple
    assert config_lib.from_dict(Toy, {"gamma": [0.5, 0.6]}).gamma == [0.5, 0.6]
    assert config_lib.from_dict(Toy, {}) == Toy()


def test_from_dict_names_every_unknown_field():
    with pytest.raises(ValueError) as error:
        config_lib.from_dict(Toy, {"zeta": 1, "gamma": 0.5, "alpha": 2})
    assert str(error.value) == "unknown Toy field(s): alpha, zeta"


def test_stack_gives_leaves_a_leading_axis_and_keeps_statics():
    stacked = config_lib.stack([Toy(learning_rate=0.1), Toy(learning_rate=0.2), Toy(gamma=0.5)])
    np.testing.assert_allclose(stacked.learning_rate, [0.1, 0.2, 0.5])
    np.testing.assert_allclose(stacked.gamma, [0.9, 0.9, 0.5])
    assert isinstance(stacked.gamma, np.ndarray)
    assert (stacked.env_id, stacked.hidden, stacked.steps) == ("CartPole-v1", (8, 4), 3)
    single = config_lib.stack([Toy()])
    assert single.learning_rate.shape == (1,)


def test_stack_refuses_an_empty_list_and_differing_static_fields():
    with pytest.raises(ValueError, match="^stack needs at least one config$"):
        config_lib.stack([])
    for configs in ([Toy(), Toy(steps=4)], [Toy(), Toy(learning_rate=0.1), Toy(steps=4)]):
        with pytest.raises(ValueError) as error:
            config_lib.stack(configs)
        assert str(error.value) == (
            "cannot stack configs that differ in static field 'steps' (3 vs 4): "
            "static fields fix the program; run one program per value"
        )


def _define_bounded():
    from rljax.core.config import HIDDEN_SIZES, POSITIVE, POSITIVE_INT, UNIT_INTERVAL

    @config_dataclass
    class Bounded:
        steps: int = static(3, "a positive count", POSITIVE_INT)
        hidden: tuple = static((8,), "layer sizes", HIDDEN_SIZES)
        mode: str = static("a", "one of two", ("a", "b"))
        flag: bool = static(True, "a flag", config_lib.BOOL)
        rate: float = leaf(0.5, "a step size", POSITIVE)
        gamma: float = leaf(0.9, "a discount", UNIT_INTERVAL)

        def __post_init__(self):
            # a rule tying two fields: it may assume each is valid on its own (steps > 0)
            if 12 % self.steps:
                raise ValueError(f"Bounded.steps = {self.steps} is invalid: must divide 12")

    return Bounded


@pytest.mark.parametrize("field, value, message", [
    ("steps", 0, "Bounded.steps = 0 is invalid: must be a positive integer"),
    ("hidden", (), "Bounded.hidden = () is invalid: must be a non-empty tuple of positive integers"),
    ("mode", "c", "Bounded.mode = 'c' is invalid: allowed values are 'a', 'b'"),
    ("flag", 1, "Bounded.flag = 1 is invalid: must be True or False"),
    ("rate", 0.0, "Bounded.rate = 0.0 is invalid: must be > 0"),
    ("gamma", 1.5, "Bounded.gamma = 1.5 is invalid: must be in [0, 1]"),
    ("steps", 5, "Bounded.steps = 5 is invalid: must divide 12"),
])
def test_declared_field_rules_are_checked_before_the_class_rules(field, value, message):
    Bounded = _define_bounded()
    with pytest.raises(ValueError) as raised:
        Bounded(**{field: value})
    assert str(raised.value).startswith(message)


def test_declared_rules_skip_traced_leaves_and_pass_valid_values():
    Bounded = _define_bounded()
    bounded = Bounded(steps=4, rate=1e-3, gamma=1.0)
    assert jax.jit(lambda c: c.rate * 2)(bounded) == pytest.approx(2e-3)
    assert jax.vmap(lambda c: c.gamma)(config_lib.stack([bounded, Bounded(steps=4, gamma=0.0)])).shape == (2,)
