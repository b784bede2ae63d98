"""The SAC/TD3 benchmarks' own pieces, without the peers installed: rejax's five-value step
adapter on rljax's Pendulum-v1, the config mapping to rejax's names, the products' FLOP counts
against XLA's own count, and the time-to-solve script's ratios and hidden venv paths."""

from __future__ import annotations

import copy

import chex
import jax
import jax.numpy as jnp
import pytest

import rljax
from benchmarks import _rejax, sac_speed, sac_time_to_solve, sb3_pendulum


def test_five_values_folds_terminated_or_truncated_into_done():
    for terminated, truncated, done in ((False, False, False), (True, False, True),
                                        (False, True, True), (True, True, True)):
        out = _rejax.five_values(("obs", "state", 1.5, jnp.array(terminated), jnp.array(truncated), {}))
        assert len(out) == 5 and out[:3] == ("obs", "state", 1.5) and out[4] == {}
        assert bool(out[3]) is done


def test_adapter_steps_rljax_pendulum_as_gymnax_old_five_values():
    env, params = rljax.make("Pendulum-v1")
    adapted = copy.deepcopy(_rejax.FiveValueStep(env))  # rejax deep-copies its config
    assert adapted.default_params == env.default_params
    assert adapted.action_space(params).shape == (1,)
    obs, state = adapted.reset(jax.random.key(0), params)
    key, action = jax.random.key(1), jnp.array([0.5])
    out = adapted.step(key, state, action, params)
    six = env.step(key, state, action, params)
    assert len(out) == 5 and not bool(out[3])
    chex.assert_trees_all_equal(out[:3], six[:3])
    # one step before Pendulum's 200-step limit: the next step is a truncation, so done
    last = state.replace(time=jnp.int32(params.max_steps_in_episode - 1))
    assert bool(adapted.step(key, last, action, params)[3])


def test_rejax_arguments_use_rejax_names_for_the_matched_config():
    kwargs = sac_speed.rejax_kwargs(1500, 100)
    sac, td3 = kwargs["sac"], kwargs["td3"]
    assert sac["fill_buffer"] == td3["fill_buffer"] == 100
    assert sac["polyak"] == pytest.approx(1 - 0.005) and sac["num_epochs"] == 1
    assert sac["batch_size"] == 256 and sac["hidden_layer_sizes"] == (256, 256)
    assert sac["eval_freq"] == sac["total_timesteps"] == 1500 and sac["skip_initial_evaluation"]
    # rejax's TD3 takes no sizes: they travel apart, for make_train's networks
    assert "hidden_layer_sizes" not in td3 and td3["hidden"] == (256, 256)
    assert (td3["policy_delay"], td3["target_noise"], td3["target_noise_clip"]) == (2, 0.2, 0.5)
    rl = sac_speed.rljax_configs(1500, 100)
    assert rl["td3"].policy_noise == td3["target_noise"] and rl["sac"].tau == pytest.approx(1 - sac["polyak"])


@pytest.mark.parametrize("algorithm", ["sac", "td3"])
def test_products_flops_match_xla_count_of_the_floor_program(algorithm):
    # XLA's own count of one loop step: every @ product, plus the weight updates' few
    # elementwise FLOPs (2 per weight), so ours is a little below it
    batch = 32
    ours = sac_speed.sac_flops(batch) if algorithm == "sac" else sac_speed.td3_flops(batch, 2)
    theirs = sac_speed.xla_flops_per_step(algorithm, batch, 2)
    assert ours <= theirs <= ours * 1.01


def test_sac_flops_by_hand():
    # per row: actor 3-256-256-2 has 66,816 multiply-adds, each critic 4-256-256-1 66,816;
    # forwards: actor twice, critics six times (2 target, 2 online, 2 in the actor's loss);
    # critic backward 2 x (2 x 66,816 - 4 x 256); critics' input gradients 2 x 66,816;
    # actor backward 2 x 66,816 - 3 x 256
    per_row = 2 * 66_816 + 6 * 66_816 + 2 * (2 * 66_816 - 1024) + 2 * 66_816 + (2 * 66_816 - 768)
    assert sac_speed.sac_flops(1) == 2 * per_row


def test_products_program_runs_finite():
    out = jax.jit(sac_speed.products_only("td3", 4, 8))(jax.random.key(0))
    chex.assert_tree_all_finite(out)


def test_time_to_solve_ratios_and_hidden_venv_paths():
    entries = {"sac": {"wall_s": 40.0, "wall_s_per_seed": 5.0},
               "sbx": {"sac": {"train_s_per_seed": 100.0}}}
    assert sac_time_to_solve.ratios(entries) == {"sbx_per_seed_over_rljax_sac_per_seed": 20.0,
                                                 "sbx_per_seed_over_rljax_sac_all_seeds": 2.5}
    argv = ["x", "--sbx-python", "/v/sbx/bin/python", "--sb3-python=/v/sb3/bin/python", "--seeds", "8"]
    assert sac_time_to_solve.command_line(argv, {"sbx": "/v/sbx/bin/python", "sb3": "/v/sb3/bin/python"}) == [
        "x", "--sbx-python", "<sbx python>", "--sb3-python=<sb3 python>", "--seeds", "8"]


def test_peer_summary_judges_the_mean_over_seeds():
    solved = sb3_pendulum.summary([-150.0, -240.0], [10.0, 30.0], [1.0, 1.0], 20_000)
    assert solved["solved"] and solved["mean"] == -195.0 and solved["min"] == -240.0
    assert solved["train_s_per_seed"] == 20.0 and solved["wall_s"] == 42.0
    assert not sb3_pendulum.summary([-150.0, -260.0], [1.0, 1.0], [0.0, 0.0], 20_000)["solved"]
    with pytest.raises(ValueError, match="'sb3' or 'sbx'"):
        sb3_pendulum.sac_class("cleanrl")
