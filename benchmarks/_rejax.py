"""rejax 0.1.3's SAC and TD3 on rljax's environments, through a five-value step adapter.

rejax (PyPI `rejax==0.1.3`, never a dependency of rljax: `benchmarks/README.md` says how to make
the venv that has it beside rljax) unpacks an env's step as gymnax's old five values
`(obs, state, reward, done, info)`: in `collect_transitions` (its `self.vmap_step`, a vmap of
`self.env.step`) and in `rejax.evaluate.evaluate_single`. gymnax >= 1.0's `step`, which rljax's
environments inherit, returns six, `(obs, state, reward, terminated, truncated, info)`, so rejax
as installed fails on every current env. Both call sites reach the env through the algorithm's
`env` field, so the adapter is the env itself: `FiveValueStep(env)` is what `SAC.create(env=...)`
gets, and it hands rejax `done = terminated | truncated` (rejax's own meaning of done: it does not
bootstrap at a time-limit cut). Nothing of rejax is copied here; it is imported where used.
"""

from __future__ import annotations

from typing import Any

REJAX_VERSION = "0.1.3"


class FiveValueStep:
    """An env whose `step` returns gymnax's old five values; everything else is the wrapped env's.

    `step(key, state, action, params) -> (obs, state, reward, done, info)` with
    `done = terminated | truncated` (bool[]); `reset`, the spaces, `default_params` and the other
    attributes are the wrapped env's own.
    """

    def __init__(self, env: Any):
        self.env = env

    def __getattr__(self, name: str) -> Any:
        # only reached for names this class lacks: everything but `env` and `step` (and, while
        # copy.deepcopy rebuilds one, before `env` is set: then an AttributeError, as for any object)
        if "env" not in self.__dict__:
            raise AttributeError(name)
        return getattr(self.__dict__["env"], name)

    def step(self, key: Any, state: Any, action: Any, params: Any = None) -> tuple:
        """One step of the wrapped env, its `terminated | truncated` folded into one `done`."""
        return five_values(self.env.step(key, state, action, params))


def five_values(step_output: tuple) -> tuple:
    """gymnax >= 1.0's six-value step output as the five values rejax unpacks."""
    obs, state, reward, terminated, truncated, info = step_output
    return obs, state, reward, terminated | truncated, info


def sac_kwargs(*, total_timesteps: int, learning_starts: int, batch_size: int, hidden: tuple[int, ...],
               learning_rate: float, gamma: float, tau: float, buffer_size: int) -> dict[str, Any]:
    """rejax `SAC.create` keyword arguments for a config matched to rljax's (see `sac_speed`).

    rejax's names: `fill_buffer` is learning_starts (it trains once global_step > fill_buffer),
    `polyak` is 1 - tau, `num_epochs` the gradient steps per env step (1 here), one learning rate
    for actor, critics and temperature, ReLU layers of `hidden` widths. Evaluation is switched
    off: a single period of `total_timesteps` (`eval_freq`) and no initial evaluation;
    `make_train` replaces the callback itself, so the timed program is training only.
    """
    return dict(total_timesteps=total_timesteps, eval_freq=total_timesteps, skip_initial_evaluation=True,
                num_envs=1, buffer_size=buffer_size, fill_buffer=learning_starts, batch_size=batch_size,
                hidden_layer_sizes=tuple(hidden), agent_kwargs={"activation": "relu"},
                learning_rate=learning_rate, gamma=gamma, polyak=1.0 - tau, target_update_freq=1,
                num_epochs=1)


def td3_kwargs(*, total_timesteps: int, learning_starts: int, batch_size: int, hidden: tuple[int, ...],
               learning_rate: float, gamma: float, tau: float, buffer_size: int, policy_delay: int,
               exploration_noise: float, target_noise: float, target_noise_clip: float) -> dict[str, Any]:
    """rejax `TD3.create` keyword arguments for a config matched to rljax's (see `sac_kwargs`).

    rejax 0.1.3's TD3 fixes its networks at two layers of 64 (`create_agent` passes
    `hidden_layer_sizes=(64, 64)` beside the user's kwargs, so giving the sizes is a duplicate
    keyword): `make_train` puts rejax's own `DeterministicPolicy` and `QNetwork` of `hidden`
    widths in their place, with ReLU, before the parameters are made. The `hidden` given here is
    only recorded for that (key `"hidden"`, removed before `create`).
    """
    kwargs = sac_kwargs(total_timesteps=total_timesteps, learning_starts=learning_starts,
                        batch_size=batch_size, hidden=hidden, learning_rate=learning_rate,
                        gamma=gamma, tau=tau, buffer_size=buffer_size)
    del kwargs["hidden_layer_sizes"], kwargs["agent_kwargs"]
    return dict(kwargs, policy_delay=policy_delay, exploration_noise=exploration_noise,
                target_noise=target_noise, target_noise_clip=target_noise_clip, hidden=tuple(hidden))


def no_evaluation(algo: Any, train_state: Any, rng: Any) -> Any:
    """rejax's eval callback, replaced: nothing evaluated, an empty result."""
    import jax.numpy as jnp

    return jnp.zeros(())


def make_train(algorithm: str, env: Any, env_params: Any, kwargs: dict[str, Any]):
    """train(key) -> rejax's final train state: rejax's `SAC` or `TD3` (`algorithm` "sac" or
    "td3") created on `FiveValueStep(env)` with `kwargs` (`sac_kwargs` / `td3_kwargs`), its
    evaluation removed."""
    import rejax
    from flax import linen as nn
    from rejax.networks import DeterministicPolicy, QNetwork

    kwargs = dict(kwargs)
    hidden = kwargs.pop("hidden", None)
    cls = {"sac": rejax.SAC, "td3": rejax.TD3}[algorithm]
    algo = cls.create(env=FiveValueStep(env), env_params=env_params, **kwargs)
    if algorithm == "td3":
        actor = DeterministicPolicy(algo.actor.action_dim, algo.actor.action_range,
                                    hidden_layer_sizes=hidden, activation=nn.relu)
        algo = algo.replace(actor=actor, critic=QNetwork(hidden_layer_sizes=hidden, activation=nn.relu))
    algo = algo.replace(eval_callback=no_evaluation)

    def train(key):
        train_state, _ = algo.train(key)
        return train_state

    return train


def version() -> str | None:
    """The installed rejax's version, or None where it is not importable."""
    try:
        from importlib import metadata

        return metadata.version("rejax")
    except Exception:  # noqa: BLE001  (not installed: reported as None)
        return None
