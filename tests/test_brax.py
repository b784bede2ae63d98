"""Brax's environments through `rljax.make("brax/<name>")` (issue 37): the one-line error without
the extra (runs everywhere), the ids `make` lists, and, where brax is installed, the gymnax API
of the wrapper (truncation at the episode limit, never termination; auto-reset; float32), a few
PPO iterations with finite metrics and the command line (train, eval, plot; render refuses)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import rljax
from rljax.envs import brax as brax_envs

# Brax compiles slowly on a CPU (minutes for a PPO program on a loaded 2-core machine)
pytestmark = [pytest.mark.timeout(1800), pytest.mark.xdist_group("brax")]


def test_without_the_extra_make_says_in_one_line_how_to_install_it():
    """brax made unimportable in a fresh process (sys.modules["brax"] = None blocks the import):
    the error is one line naming the extra."""
    code = textwrap.dedent("""
        import sys
        sys.modules["brax"] = None
        import rljax
        try:
            rljax.make("brax/inverted_pendulum")
        except ImportError as error:
            print(repr(str(error)))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    message = eval(out.stdout.strip().splitlines()[-1])  # noqa: S307 (our own repr)
    assert "\n" not in message
    assert "pip install 'rljax[brax]'" in message


def test_make_lists_the_brax_ids_it_knows():
    assert rljax.envs.brax_ids() == tuple("brax/" + n for n in brax_envs.NAMES)
    assert "brax/inverted_pendulum" in rljax.envs.brax_ids()
    with pytest.raises(ValueError, match="brax/inverted_pendulum"):
        rljax.make("NoSuchEnv-v0")
    with pytest.raises(ValueError, match="unknown Brax environment id 'brax/nope'.*brax/hopper"):
        rljax.make("brax/nope")


def test_the_listed_names_are_braxs_registry_less_its_stub():
    envs = pytest.importorskip("brax.envs")
    assert set(brax_envs.NAMES) == set(envs._envs) - {"fast"}


def test_the_episode_limit_is_truncation_never_termination_and_auto_resets():
    """inverted_pendulum under zero force for a 4-step limit: the pole does not fall in 4 steps,
    so steps 4 and 8 are truncated and not terminated, the returned observation is a fresh
    reset's and final_observation the step's own; rewards are 1 per step, float32."""
    pytest.importorskip("brax")
    import jax
    import jax.numpy as jnp

    from rljax.core.rollout import init_runner, rollout

    env, params = rljax.make("brax/inverted_pendulum")
    params = params.replace(max_steps_in_episode=4)
    assert env.action_space(params).shape == (1,) and env.observation_space(params).shape == (4,)
    runner = init_runner(jax.random.key(0), env, params, 4)
    zero_policy = lambda p, obs, key: (jnp.zeros((obs.shape[0], 1)), None)  # noqa: E731
    _, transitions, completed = jax.jit(
        lambda r: rollout(jax.random.key(1), r, zero_policy, None, env, params, 9)
    )(runner)
    expected = np.zeros((9, 4), bool)
    expected[[3, 7]] = True
    np.testing.assert_array_equal(transitions.truncated, expected)
    np.testing.assert_array_equal(transitions.terminated, np.zeros((9, 4), bool))
    np.testing.assert_array_equal(completed.lengths[3], [4] * 4)
    assert transitions.reward.dtype == transitions.obs.dtype == jnp.float32
    np.testing.assert_array_equal(transitions.reward, np.ones((9, 4)))
    # after the cut: the next step starts from a reset (near the origin), not from where it was
    assert not np.allclose(transitions.next_obs[3], transitions.obs[4])


def test_a_few_ppo_iterations_on_brax_have_finite_metrics():
    pytest.importorskip("brax")
    import chex
    import jax

    from rljax.algos import ppo

    config = ppo.Config(env_id="brax/inverted_pendulum", num_envs=4, num_steps=16, num_minibatches=2,
                        update_epochs=1, total_timesteps=4 * 16 * 3, actor_hidden=(8,),
                        critic_hidden=(8,), normalize_observations=True, normalize_rewards=True)
    state, metrics = jax.jit(ppo.train, static_argnums=1)(jax.random.key(0), config)
    chex.assert_tree_all_finite((state.params, state.normalizer, metrics))
    assert int(metrics["episodes_completed"].sum()) > 0  # random force drops the pole quickly
    assert not bool(metrics["diverged"][-1])


@pytest.fixture(scope="module")
def brax_run(tmp_path_factory):
    pytest.importorskip("brax")
    from rljax import cli

    out = tmp_path_factory.mktemp("brax_cli") / "ppo-brax"
    status = cli.main(["train", "ppo", "--env", "brax/inverted_pendulum", "--seeds", "2",
                       "--no-progress", "--eval-episodes", "2", "--out", str(out),
                       "--num-envs", "4", "--num-steps", "32", "--total-timesteps", "256",
                       "--num-minibatches", "2", "--update-epochs", "1", "--actor-hidden", "8",
                       "--critic-hidden", "8", "--normalize-observations"])
    assert status == 0
    return out


def test_the_command_line_trains_evaluates_and_plots_a_brax_run(brax_run, tmp_path, capsys):
    from rljax import cli

    assert cli.main(["eval", str(brax_run), "--episodes", "2"]) == 0
    printed = capsys.readouterr().out
    assert "brax/inverted_pendulum" in printed or "seed" in printed
    figure = tmp_path / "curve.png"
    assert cli.main(["plot", str(brax_run), "--out", str(figure)]) == 0
    assert figure.stat().st_size > 0


def test_render_refuses_a_brax_run_naming_why(brax_run, tmp_path, capsys):
    from rljax import cli

    status = cli.main(["render", str(brax_run), "--out", str(tmp_path / "x.gif")])
    assert status != 0
    assert "does not draw Brax environments" in capsys.readouterr().err
