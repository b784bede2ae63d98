"""Tuned presets: `ALGO.tuned(env_id, **overrides)` and `rljax train ALGO --tuned`."""

from __future__ import annotations

import json

import pytest

from rljax import cli
from rljax.algos import dqn, ppo, pqn, reinforce
from rljax.core.config import tuned_config

# The environments each issue asks a preset for (issue 12: CartPole, Acrobot, MountainCar;
# issue 13: Pendulum, MountainCarContinuous).
EXPECTED = {
    ppo: {"CartPole-v1", "Acrobot-v1", "MountainCar-v0", "Pendulum-v1", "MountainCarContinuous-v0"},
    dqn: {"CartPole-v1", "Acrobot-v1", "MountainCar-v0"},
    reinforce: {"CartPole-v1", "Acrobot-v1", "Pendulum-v1"},
    # issue 36: CartPole at <= 100k steps, three MinAtar games at <= 5M
    pqn: {"CartPole-v1", "Breakout-MinAtar", "SpaceInvaders-MinAtar", "Asterix-MinAtar"},
}
# The budgets: a preset may use at most these env steps (REINFORCE: step slots).
BUDGETS = {
    (ppo, "CartPole-v1"): 100_000, (ppo, "Acrobot-v1"): 1_000_000,
    (ppo, "MountainCar-v0"): 1_000_000, (ppo, "Pendulum-v1"): 500_000,
    (ppo, "MountainCarContinuous-v0"): 100_000,  # issue 37
    (dqn, "CartPole-v1"): 50_000, (dqn, "Acrobot-v1"): 100_000, (dqn, "MountainCar-v0"): 120_000,
    (pqn, "CartPole-v1"): 100_000, (pqn, "Breakout-MinAtar"): 5_000_000,
    (pqn, "SpaceInvaders-MinAtar"): 5_000_000, (pqn, "Asterix-MinAtar"): 5_000_000,
}
CASES = [(module, env_id) for module, ids in EXPECTED.items() for env_id in sorted(ids)]


@pytest.mark.parametrize("module, env_id", CASES, ids=[f"{m.__name__.split('.')[-1]}-{e}" for m, e in CASES])
def test_tuned_returns_a_valid_config_within_the_budget(module, env_id):
    config = module.tuned(env_id)
    assert isinstance(config, module.Config)
    assert config.env_id == env_id
    assert config != module.Config(env_id=env_id)  # a preset changes something
    assert config.total_timesteps <= BUDGETS.get((module, env_id), 1_000_000)
    for field, value in module.PRESETS[env_id].fields.items():
        assert getattr(config, field) == value
    assert module.PRESETS[env_id].source  # says where it comes from


def test_every_listed_env_has_a_preset_and_nothing_else():
    for module, ids in EXPECTED.items():
        assert set(module.PRESETS) == ids


@pytest.mark.parametrize("module", [ppo, dqn, reinforce, pqn])
def test_an_env_without_a_preset_raises_listing_those_with_one(module):
    with pytest.raises(ValueError) as error:
        module.tuned("FrozenLake-v1")
    message = str(error.value)
    assert "'FrozenLake-v1'" in message
    for env_id in module.PRESETS:
        assert repr(env_id) in message


def test_overrides_replace_the_presets_fields_and_are_validated():
    config = ppo.tuned("CartPole-v1", learning_rate=5e-4, total_timesteps=4096)
    assert (config.learning_rate, config.total_timesteps) == (5e-4, 4096)
    assert config.num_steps == ppo.PRESETS["CartPole-v1"].fields["num_steps"]  # the rest stays
    with pytest.raises(ValueError, match="learning_rate"):
        ppo.tuned("CartPole-v1", learning_rate=-1.0)
    with pytest.raises(TypeError, match="not_a_field"):
        dqn.tuned("CartPole-v1", not_a_field=1)
    with pytest.raises(TypeError, match="env_id"):
        dqn.tuned("CartPole-v1", env_id="Acrobot-v1")


def test_presets_are_not_shared_mutable_state():
    before = dict(dqn.PRESETS["CartPole-v1"].fields)
    dqn.tuned("CartPole-v1", batch_size=32)
    assert dqn.PRESETS["CartPole-v1"].fields == before


# --- the command line ------------------------------------------------------------------------


@pytest.mark.timeout(240)
def test_cli_tuned_starts_from_the_preset_and_given_flags_override_it(tmp_path):
    out = tmp_path / "run"
    status = cli.main(["train", "dqn", "--env", "CartPole-v1", "--tuned", "--total-timesteps", "1024",
                       "--learning-starts", "256", "--gradient-steps", "2", "--seeds", "1",
                       "--eval-episodes", "1", "--chunks", "1", "--no-progress", "--out", str(out)])
    assert status == 0
    info = json.loads((out / "config.json").read_text())
    assert info["tuned"] is True
    expected = dict(dqn.PRESETS["CartPole-v1"].fields, total_timesteps=1024, learning_starts=256,
                    gradient_steps=2)
    for field, value in expected.items():
        assert info["config"][field] == (list(value) if isinstance(value, tuple) else value), field


def test_cli_without_tuned_keeps_the_defaults(tmp_path):
    values = cli.parse(cli.options_class("dqn", dqn.Config), ["--env", "CartPole-v1"], "rljax train dqn")
    _, config = cli.split_options(values, dqn, ["--env", "CartPole-v1"])
    assert config == dqn.Config(env_id="CartPole-v1")


def test_cli_tuned_given_bool_flags_override_too():
    args = ["--env", "CartPole-v1", "--tuned", "--no-anneal-lr", "--clip-value-loss"]
    values = cli.parse(cli.options_class("ppo", ppo.Config), args, "rljax train ppo")
    _, config = cli.split_options(values, ppo, args)
    assert config == ppo.tuned("CartPole-v1", anneal_lr=False, clip_value_loss=True)


@pytest.mark.parametrize("argv, message", [
    (["train", "reinforce", "--env", "MountainCar-v0", "--tuned"], "presets exist for"),
    (["train", "ppo", "--env", "FrozenLake-v1", "--tuned"], "presets exist for"),
])
def test_cli_tuned_refusals_print_one_line_and_exit_2(argv, message, tmp_path, capsys):
    assert cli.main([*argv, "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_tuned_refusals_are_these_messages():
    with pytest.raises(ValueError) as error:
        reinforce.tuned("FrozenLake-v1")
    assert str(error.value) == ("env_id = 'FrozenLake-v1' has no tuned REINFORCE preset; presets "
                                "exist for: 'CartPole-v1', 'Acrobot-v1', 'Pendulum-v1'")
    with pytest.raises(TypeError) as error:  # through tuned() Python itself refuses a 2nd env_id
        tuned_config(reinforce.Config, reinforce.PRESETS, "CartPole-v1", {"env_id": "Acrobot-v1"})
    assert str(error.value) == ("tuned('CartPole-v1') got override(s) env_id that set the env "
                                "twice (it is the first argument)")
    with pytest.raises(TypeError) as error:
        reinforce.tuned("CartPole-v1", zeta=1, alpha=2)
    message = str(error.value)
    assert message.startswith("tuned('CartPole-v1') got override(s) alpha, zeta that are not "
                              "REINFORCE Config fields; fields: num_envs, total_timesteps, ")
    assert "env_id" not in message.split("fields:")[-1]


# rl-baselines3-zoo's hyperparams/ppo.yml (DLR-RM/rl-baselines3-zoo at 00128b5), the presets'
# stated source, copied here as the zoo writes it: an independent record to check the table
# against (SB3's PPO defaults where the zoo sets nothing: batch_size 64, learning_rate 3e-4,
# clip_range 0.2). Each preset's documented departures are listed beside it.
ZOO_PPO = {
    "CartPole-v1": (dict(n_envs=8, n_timesteps=1e5, n_steps=32, batch_size=256, gae_lambda=0.8,
                         gamma=0.98, n_epochs=20, ent_coef=0.0, learning_rate="lin_0.001"), {}),
    "Acrobot-v1": (dict(normalize=True, n_envs=16, n_timesteps=1e6, n_steps=256, gae_lambda=0.94, gamma=0.99,
                        n_epochs=4, ent_coef=0.0),
                   # 1e-3 instead of 3e-4 (a sweep on other seeds), without the zoo's VecNormalize
                   {"learning_rate": 1e-3, "normalize_observations": False, "normalize_rewards": False}),
    "MountainCar-v0": (dict(normalize=True, n_envs=16, n_timesteps=1e6, n_steps=16, gae_lambda=0.98,
                            gamma=0.99, n_epochs=4, ent_coef=0.0), {}),
    "Pendulum-v1": (dict(n_envs=4, n_timesteps=1e5, n_steps=1024, gae_lambda=0.95, gamma=0.9,
                         n_epochs=10, ent_coef=0.0, learning_rate=1e-3, clip_range=0.2),
                    {"total_timesteps": 500_000}),  # 5x the zoo's budget, without gSDE
}


@pytest.mark.parametrize("env_id", sorted(ZOO_PPO))
def test_ppo_presets_are_the_zoo_hyperparameters_they_cite(env_id):
    zoo, departures = ZOO_PPO[env_id]
    learning_rate = zoo.get("learning_rate", 3e-4)
    annealed = isinstance(learning_rate, str)
    expected = {
        "num_envs": zoo["n_envs"], "num_steps": zoo["n_steps"], "update_epochs": zoo["n_epochs"],
        "num_minibatches": zoo["n_envs"] * zoo["n_steps"] // zoo.get("batch_size", 64),
        "total_timesteps": int(zoo["n_timesteps"]), "gamma": zoo["gamma"],
        "gae_lambda": zoo["gae_lambda"], "ent_coef": zoo["ent_coef"],
        "learning_rate": float(learning_rate.removeprefix("lin_")) if annealed else learning_rate,
        "anneal_lr": annealed, "clip_eps": zoo.get("clip_range", 0.2),
        # the zoo's `normalize: true` is SB3's VecNormalize of observations and rewards
        "normalize_observations": zoo.get("normalize", False),
        "normalize_rewards": zoo.get("normalize", False),
        **departures,
    }
    config = ppo.tuned(env_id)
    assert {field: getattr(config, field) for field in expected} == expected
