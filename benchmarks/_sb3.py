"""What the Stable-Baselines3 workers (benchmarks/sb3_cartpole.py, benchmarks/sb3_pendulum.py)
share. Imports only Gymnasium: the workers run in a venv of the peer's, without rljax or jax."""

from __future__ import annotations


def greedy_returns(model, env_id: str, seed: int, episodes: int) -> list[float]:
    """Undiscounted returns of `episodes` greedy episodes of `model` (SB3's or SBX's `predict`,
    deterministic) on a fresh `env_id`, episode i reset with seed 10_000 (seed + 1) + i."""
    import gymnasium as gym

    env = gym.make(env_id)
    discrete = isinstance(env.action_space, gym.spaces.Discrete)
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=10_000 * (seed + 1) + episode)
        done, total = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(int(action) if discrete else action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return returns
