"""The tuned presets, one table: for each environment, the algorithms with a tuned Config, the
fields that differ from that Config's defaults and a one-line source. How each was chosen (the
sweeps, the seeds, the budgets tried) is in docs/preset_sources.md; the measured results are
in results/presets.json (`python -m benchmarks.presets`).

`ALGO.tuned(env_id, **overrides)` reads this table through `tuned`.
"""

from __future__ import annotations

from typing import Any

from rljax.core.config import Preset, tuned_config

ZOO = "rl-baselines3-zoo hyperparams"

# REINFORCE's defaults before 2026-12-18, which the lecture's experiment and the CartPole preset
# keep: the notes' REINFORCE (8 episodes per update, no entropy bonus, pure Monte-Carlo returns).
REINFORCE_EARLIER_DEFAULTS = dict(num_envs=8, ent_coef=0.0, bootstrap_truncation=False)

# purejaxql's pqn_minatar.yaml (written for Asterix, run for every MinAtar game) at 5M of its 10M
# steps: epsilon decays over its first 1M steps (0.2 of 5M; its 0.1 of 10M); its input scaling by
# 1/255 is left out (the torso's LayerNorm makes the scale of an image all but irrelevant).
PQN_MINATAR = dict(total_timesteps=5_000_000, num_envs=128, num_steps=32, update_epochs=2,
                   num_minibatches=32, learning_rate=5e-4, q_lambda=0.65, epsilon_end=0.05,
                   epsilon_decay_fraction=0.2, reward_scale=1.0, hidden_sizes=(128,))
PQN_MINATAR_SOURCE = ("purejaxql's (github.com/mttga/purejaxql, 47af6d7) pqn_minatar.yaml at 5M of "
                      "its 10M steps, epsilon over its first 1M; its conv 16 + dense 128 network")

PRESETS: dict[str, dict[str, Preset]] = {
    "CartPole-v1": {
        "ppo": Preset(
            dict(total_timesteps=100_000, num_envs=8, num_steps=32, update_epochs=20,
                 num_minibatches=1, gamma=0.98, gae_lambda=0.8, ent_coef=0.0,
                 learning_rate=1e-3, clip_value_loss=False),
            f"{ZOO}/ppo.yml CartPole-v1 (its lin_1e-3 as an annealed lr; clip range not annealed)",
        ),
        "reinforce": Preset(
            dict(total_timesteps=240_000, baseline="value", **REINFORCE_EARLIER_DEFAULTS),
            "rljax's REINFORCE defaults before 2026-12-18 at the smallest budget where 8 other "
            "seeds all reach 475",
        ),
        "dqn": Preset(
            dict(total_timesteps=50_000, num_envs=4, learning_rate=2.3e-3, batch_size=64,
                 buffer_size=100_000, learning_starts=1_000, gamma=0.99, train_frequency=256,
                 gradient_steps=128, target_update_interval=256, epsilon_decay_steps=8_000,
                 epsilon_end=0.04, hidden_sizes=(256, 256), loss="huber", max_grad_norm=10.0,
                 n_step=5, anneal_lr=True),
            f"{ZOO}/dqn.yml CartPole-v1 with 5-step returns and the step size decayed to 0 "
            "(both chosen by sweeps on other seeds)",
        ),
        "pqn": Preset(
            dict(total_timesteps=98_304, num_envs=16, num_steps=32, num_minibatches=8,
                 hidden_sizes=(64, 64), learning_rate=5e-3, q_lambda=0.9, epsilon_end=0.01,
                 epsilon_decay_fraction=0.3),
            "purejaxql's pqn_cartpole.yaml in 98k steps: 8 minibatches, a 64-64 network, lr 5e-3, "
            "lambda 0.9, epsilon to 0.01 (sweeps: results/probes/pqn_sweep_*.json)",
        ),
    },
    "Acrobot-v1": {
        "ppo": Preset(
            dict(total_timesteps=1_000_000, num_envs=16, num_steps=256, update_epochs=4,
                 num_minibatches=64, gamma=0.99, gae_lambda=0.94, ent_coef=0.0,
                 learning_rate=1e-3, anneal_lr=False, clip_value_loss=False),
            f"{ZOO}/ppo.yml Acrobot-v1 without VecNormalize, lr 1e-3 instead of 3e-4 (a sweep "
            "on other seeds)",
        ),
        "reinforce": Preset(
            dict(total_timesteps=880_000, baseline="value"),
            "rljax's REINFORCE defaults at the smallest budget from which 8 other seeds all stay "
            "at -100 or better",
        ),
        "dqn": Preset(
            dict(total_timesteps=100_000, num_envs=4, learning_rate=6.3e-4, batch_size=128,
                 buffer_size=50_000, learning_starts=0, gamma=0.99, train_frequency=4,
                 gradient_steps=4, target_update_interval=248, epsilon_decay_steps=12_000,
                 epsilon_end=0.1, hidden_sizes=(128, 128), loss="huber", max_grad_norm=10.0),
            f"{ZOO}/dqn.yml Acrobot-v1 with a 128-128 Q-network and target interval 248",
        ),
    },
    "MountainCar-v0": {
        "ppo": Preset(
            dict(total_timesteps=1_000_000, num_envs=16, num_steps=16, update_epochs=4,
                 num_minibatches=4, gamma=0.99, gae_lambda=0.98, ent_coef=0.0,
                 learning_rate=3e-4, anneal_lr=False, clip_value_loss=False,
                 normalize_observations=True, normalize_rewards=True),
            f"{ZOO}/ppo.yml MountainCar-v0 with its VecNormalize (observations and rewards)",
        ),
        "dqn": Preset(
            dict(total_timesteps=120_000, num_envs=4, learning_rate=4e-3, batch_size=128,
                 buffer_size=10_000, learning_starts=1_000, gamma=0.98, train_frequency=16,
                 gradient_steps=8, target_update_interval=608, epsilon_decay_steps=24_000,
                 epsilon_end=0.07, hidden_sizes=(128, 128), loss="huber", max_grad_norm=10.0,
                 n_step=3),
            f"{ZOO}/dqn.yml MountainCar-v0 with a 128-128 Q-network, target interval 608 and "
            "3-step returns (a sweep on other seeds)",
        ),
    },
    "Pendulum-v1": {
        "ppo": Preset(
            dict(total_timesteps=500_000, num_envs=4, num_steps=1024, update_epochs=10,
                 num_minibatches=64, gamma=0.9, gae_lambda=0.95, ent_coef=0.0,
                 learning_rate=1e-3, anneal_lr=False, clip_value_loss=False),
            f"{ZOO}/ppo.yml Pendulum-v1 without gSDE",
        ),
        "reinforce": Preset(
            dict(total_timesteps=1_000_000, baseline="value", gamma=0.9),
            "rljax's REINFORCE defaults with the zoo's PPO discount for Pendulum-v1",
        ),
        "sac": Preset(
            dict(total_timesteps=20_000, learning_rate=1e-3, buffer_size=20_000,
                 actor_hidden=(64, 64), critic_hidden=(64, 64)),
            f"{ZOO}/sac.yml Pendulum-v1 (20k steps, lr 1e-3) with 64-64 networks; at 10k, 2 of 32 "
            "seeds ended below -250",
        ),
        "td3": Preset(
            dict(total_timesteps=20_000, learning_rate=1e-3, buffer_size=20_000, gamma=0.98,
                 learning_starts=1_000, actor_hidden=(64, 64), critic_hidden=(64, 64)),
            f"{ZOO}/td3.yml Pendulum-v1 (20k steps, lr 1e-3, gamma 0.98, noise 0.1) with 64-64 "
            "networks and 1k random steps",
        ),
    },
    "MountainCarContinuous-v0": {
        "ppo": Preset(
            dict(total_timesteps=100_000, num_envs=4, num_steps=256, update_epochs=10,
                 num_minibatches=4, gamma=0.9999, gae_lambda=0.9, ent_coef=0.0,
                 learning_rate=7.77e-5, clip_eps=0.1, max_grad_norm=5.0, vf_coef=0.19,
                 anneal_lr=False, clip_value_loss=False, normalize_observations=True,
                 normalize_rewards=True),
            f"{ZOO}/ppo.yml MountainCarContinuous-v0 with its VecNormalize, without gSDE, "
            "ent_coef 0 instead of 0.00429 (a sweep on 8 other seeds)",
        ),
        "sac": Preset(
            dict(total_timesteps=50_000, learning_rate=3e-4, buffer_size=50_000, batch_size=512,
                 learn_temperature=False, temperature=0.1, train_frequency=32, gradient_steps=32,
                 gamma=0.9999, tau=0.01, learning_starts=0, actor_hidden=(64, 64),
                 critic_hidden=(64, 64), action_noise="pink"),
            f"{ZOO}/sac.yml MountainCarContinuous-v0 with pink noise for gSDE (the goal reached on "
            "23 of 24 probe seeds; 22 at temperature 0.2)",
        ),
        "td3": Preset(
            dict(total_timesteps=300_000, learning_rate=1e-3, buffer_size=300_000,
                 action_noise="ou", exploration_noise=0.913, actor_hidden=(64, 64),
                 critic_hidden=(64, 64), normalize_observations=True),
            f"{ZOO}/td3.yml MountainCarContinuous-v0 (OU noise, std 0.913), 64-64 networks, "
            "normalised observations (probe: 93.6; 46.0 without)",
        ),
    },
    "Breakout-MinAtar": {"pqn": Preset(dict(PQN_MINATAR), PQN_MINATAR_SOURCE)},
    "SpaceInvaders-MinAtar": {"pqn": Preset(dict(PQN_MINATAR), PQN_MINATAR_SOURCE)},
    "Asterix-MinAtar": {"pqn": Preset(dict(PQN_MINATAR), PQN_MINATAR_SOURCE)},
    "FrozenLake-v1": {
        "q_learning": Preset(
            dict(total_timesteps=400_000),
            "rljax's Q-learning defaults (4x4 slippery lake), measured in results/q_learning.json",
        ),
    },
}
"""{env_id: {algorithm name: Preset}}: every tuned Config rljax ships."""


def for_algorithm(name: str) -> dict[str, Preset]:
    """{env_id: Preset} of the algorithm called `name` (a fresh dict: editing it changes nothing)."""
    return {env_id: by_algorithm[name] for env_id, by_algorithm in PRESETS.items() if name in by_algorithm}


def tuned(config_cls: type, name: str, env_id: str, overrides: dict[str, Any]) -> Any:
    """`config_cls(env_id=env_id, **preset fields, **overrides)` for algorithm `name`, validated
    (`rljax.core.config.tuned_config`: ValueError naming the envs with a preset, TypeError naming
    an override that is not a field)."""
    return tuned_config(config_cls, for_algorithm(name), env_id, overrides)
