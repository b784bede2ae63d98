"""gymnax's tools work on rljax's envs: every gymnax EnvParams/EnvState field (with gymnax's
defaults), Acrobot's torque noise as Gymnasium applies it, gymnax's Gymnasium render adapter and
Visualizer, and gymnax's opt-in transition gradients."""

from __future__ import annotations

import gymnasium
import gymnax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

import rljax
from rljax.envs import acrobot

CLASSIC_IDS = ["CartPole-v1", "Acrobot-v1", "Pendulum-v1", "MountainCar-v0", "MountainCarContinuous-v0"]


@pytest.mark.parametrize("env_id", CLASSIC_IDS)
def test_params_and_state_have_every_gymnax_field_with_gymnax_defaults(env_id):
    env, ours = rljax.make(env_id)
    gymnax_env, theirs = gymnax.make(env_id)
    assert type(env).__module__.startswith("rljax")
    missing = set(vars(theirs)) - set(vars(ours))
    assert not missing, f"{env_id} EnvParams lacks gymnax's {sorted(missing)}"
    for field, value in vars(theirs).items():
        np.testing.assert_allclose(np.asarray(getattr(ours, field)), np.asarray(value), rtol=1e-6,
                                   err_msg=f"{env_id}.{field}")
    _, our_state = env.reset(jax.random.key(0), ours)
    _, their_state = gymnax_env.reset(jax.random.key(0), theirs)
    assert set(vars(their_state)) == set(vars(our_state))


def acrobot_next_velocity_2(torques, noise_max, samples, seed):
    """Gymnasium's Acrobot from a fixed state: the second joint's next velocity, `samples`
    times, with its own uniform torque noise (`torques` replaces AVAIL_TORQUE)."""
    reference = gymnasium.make("Acrobot-v1").unwrapped
    reference.reset(seed=seed)
    reference.AVAIL_TORQUE = torques
    reference.torque_noise_max = noise_max
    out = []
    for _ in range(samples):
        reference.state = np.array([0.3, -0.2, 0.5, -0.4])
        reference.step(2)
        out.append(reference.state[3])
    return np.array(out)


ACROBOT_STATE = acrobot.EnvState(
    joint_angle1=jnp.float32(0.3), joint_angle2=jnp.float32(-0.2),
    velocity_1=jnp.float32(0.5), velocity_2=jnp.float32(-0.4), time=jnp.int32(0),
)


@pytest.mark.timeout(60)
def test_acrobot_torque_noise_is_uniform_noise_added_to_the_torque_as_gymnasium():
    env, params = rljax.make("Acrobot-v1")
    noisy = params.replace(torque_noise_max=0.5)
    keys = jax.random.split(jax.random.key(0), 2000)
    step = jax.jit(jax.vmap(env.step_env, in_axes=(0, None, None, None)))
    ours = np.asarray(step(keys, ACROBOT_STATE, 2, noisy)[1].velocity_2, np.float64)
    theirs = acrobot_next_velocity_2([-1.0, 0.0, 1.0], 0.5, 2000, seed=0)
    assert stats.ks_2samp(ours, theirs).pvalue > 1e-3
    # bounded by the noise-free outcomes at torque 1 - 0.5 and 1 + 0.5
    lo, hi = sorted(acrobot_next_velocity_2([0.0, 0.5, 1.5], 0.0, 1, seed=0)[0:1].tolist()
                    + acrobot_next_velocity_2([0.0, 1.5, 0.5], 0.0, 1, seed=0)[0:1].tolist())
    assert lo - 1e-5 <= ours.min() and ours.max() <= hi + 1e-5
    assert ours.std() > 0.1 * (hi - lo)


def test_acrobot_has_no_torque_noise_by_default():
    env, params = rljax.make("Acrobot-v1")
    assert params.torque_noise_max == 0.0
    keys = jax.random.split(jax.random.key(0), 8)
    out = jax.vmap(env.step_env, in_axes=(0, None, None, None))(keys, ACROBOT_STATE, 2, params)
    assert len(np.unique(np.asarray(out[1].velocity_2))) == 1


def rollout(env_id, num_steps=3):
    env, params = rljax.make(env_id)
    key = jax.random.key(0)
    _, state = env.reset(key, params)
    states, rewards = [], []
    for t in range(num_steps):
        states.append(state)
        key, act_key, step_key = jax.random.split(key, 3)
        action = env.action_space(params).sample(act_key)
        _, state, reward, *_ = env.step(step_key, state, action, params)
        rewards.append(reward)
    return env, params, states, jnp.cumsum(jnp.array(rewards))


@pytest.mark.parametrize("env_id", CLASSIC_IDS)
def test_gymnax_render_adapter_reads_rljax_params_and_states(env_id):
    from gymnax.visualize import vis_gym

    env, params, states, _ = rollout(env_id)
    reference = gymnasium.make(env_id).unwrapped
    vis_gym.set_gym_params(reference, env_id, params)  # looks gymnax's fields up by name
    fields = {
        "CartPole-v1": ("x", "x_dot", "theta", "theta_dot"),
        "Acrobot-v1": ("joint_angle1", "joint_angle2", "velocity_1", "velocity_2"),
        "Pendulum-v1": ("theta", "theta_dot"),
    }.get(env_id, ("position", "velocity"))
    expected = np.array([getattr(states[-1], f) for f in fields], np.float64)
    np.testing.assert_array_equal(vis_gym.get_gym_state(states[-1], env_id), expected)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("env_id", CLASSIC_IDS)
def test_gymnax_visualizer_animates_rljax_envs(env_id, tmp_path, monkeypatch):
    pytest.importorskip("pygame", reason="gymnax's Visualizer draws classic control with pygame")
    import matplotlib

    matplotlib.use("Agg")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    from gymnax.visualize import Visualizer

    env, params, states, returns = rollout(env_id)
    path = tmp_path / f"{env_id}.gif"
    Visualizer(env, params, states, returns).animate(str(path))
    assert path.stat().st_size > 0


@pytest.mark.parametrize("env_id, field, d_field_d_action", [
    ("Pendulum-v1", "theta_dot", 3.0 * 0.05),  # 3 / (m l^2) * dt
    ("MountainCarContinuous-v0", "velocity", 0.0015),  # power
])
def test_gymnax_transition_gradients_flow_through_the_action(env_id, field, d_field_d_action):
    env, params = rljax.make(env_id)
    _, state = env.reset(jax.random.key(0), params)
    differentiable = env.with_transition_gradients()

    def next_value(e, a):
        return getattr(e.step(jax.random.key(1), state, a[None], params)[1], field)

    assert float(jax.grad(lambda a: next_value(differentiable, a))(0.1)) == pytest.approx(
        d_field_d_action, rel=1e-5
    )
    assert float(jax.grad(lambda a: next_value(env, a))(0.1)) == 0.0  # stopped by default


_FRESH_IMPORT = """
import os, sys, types
os.environ["MPLBACKEND"] = "Agg"
{before}
import jax
import rljax.envs
plotting = ("seaborn", "scipy.stats", "pandas", "matplotlib.pyplot")
print(sorted(m for m in plotting if m in sys.modules))
from gymnax.environments.misc import pong
"""

_RENDER_PONG = """
import gymnax
env, params = gymnax.make("Pong-misc")
_, state = env.reset(jax.random.key(0), params)
image = env.render(state, params)                  # plt.subplots and sns.color_palette
import seaborn, matplotlib.pyplot as plt
assert type(seaborn) is types.ModuleType and type(plt) is types.ModuleType
assert pong.sns.color_palette is seaborn.color_palette and pong.plt.subplots is plt.subplots
assert image.axes.figure in [plt.figure(n) for n in plt.get_fignums()]
"""


@pytest.mark.timeout(120)
@pytest.mark.parametrize("before", ["", "import seaborn"])
def test_rljax_envs_import_gymnax_without_its_plotting_libraries_and_its_renderers_still_draw(before):
    """In a fresh process: `import rljax.envs` leaves seaborn (scipy.stats, pandas) and pyplot
    unimported; gymnax's own renderer then imports and uses the real modules. With seaborn
    imported first, gymnax gets that module itself."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    code = _FRESH_IMPORT.format(before=before)
    code += "assert pong.sns is seaborn\n" if before else _RENDER_PONG
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=110,
                          env={**os.environ, "PYTHONPATH": str(root)})
    assert done.returncode == 0, done.stderr[-2000:]
    imported = done.stdout.strip().splitlines()[0]
    assert imported == ("['matplotlib.pyplot', 'pandas', 'scipy.stats', 'seaborn']" if before else "[]"), imported
