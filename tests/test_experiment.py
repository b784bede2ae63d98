"""The seed experiment's bookkeeping: episode order, the previous-20 mean, threshold crossing."""

from __future__ import annotations

import os

import chex
import numpy as np
import pytest

from rljax.tools import lecture as experiment


def test_running_mean_averages_the_previous_window_of_episodes():
    returns = np.arange(1.0, 31.0)
    curve = experiment.running_mean(returns, window=20)
    np.testing.assert_allclose(curve[:3], [1.0, 1.5, 2.0])
    np.testing.assert_allclose(curve[19], np.mean(returns[:20]))
    np.testing.assert_allclose(curve[29], np.mean(returns[10:30]))


def test_first_crossing_needs_a_full_window():
    curve = np.array([500.0] * 5 + [480.0] * 30)
    assert experiment.first_crossing(curve, 475.0, window=20) == 20
    assert experiment.first_crossing(np.full(30, 100.0), 475.0) is None


def test_reinforce_episode_sequence_is_updates_times_envs_in_order():
    metrics = {
        "env_steps": np.array([[[10, 25]]]),  # [lrs, seeds, iterations]
        "episode_returns": np.array([[[[1.0, 2.0], [3.0, 4.0]]]]),  # [..., iterations, envs]
    }
    (((returns, at),),) = experiment.episode_sequences("reinforce", metrics, None)
    np.testing.assert_array_equal(returns, [1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(at, [10, 10, 25, 25])


def test_ppo_episode_count_is_estimated_from_the_mean_length():
    class Config:
        steps_per_iteration = 100

    metrics = {
        "env_steps": np.array([[[100, 200, 300]]]),
        "episode_return": np.array([[[0.0, 20.0, 50.0]]]),
        "episode_length": np.array([[[0.0, 20.0, 50.0]]]),  # nothing ended in iteration 0
    }
    (((returns, at),),) = experiment.episode_sequences("ppo", metrics, Config())
    np.testing.assert_array_equal(returns, [20.0] * 5 + [50.0] * 2)
    np.testing.assert_array_equal(at, [200] * 5 + [300] * 2)


# --- the verdicts, on synthetic curves --------------------------------------------------------
#
# A seed "reaching at episode e" plays e - 19 episodes of return 0, then 500s: the previous-20
# mean is first >= 475 (= 500 * 19/20) at episode e, when one 0 is left in the window. Each
# episode is 10 env steps, so it reaches at env step 10 e.

NEVER = None


def seed_sequence(reach_at, episodes=80):
    if reach_at is NEVER:
        returns = np.zeros(episodes)
    else:
        assert reach_at >= 20
        returns = np.concatenate([np.zeros(reach_at - 19), np.full(episodes, 500.0)])
    return returns, 10 * np.arange(1, len(returns) + 1)


def cell(algorithm, reach_at, lr=0.01, env_id="CartPole-v1", episodes=80):
    """experiment.summarise of one (algorithm, env, lr) with a seed per entry of `reach_at`."""
    seqs = [seed_sequence(e, episodes) for e in reach_at]
    metrics_lr = {"diverged": np.zeros((len(reach_at), 3), bool)}
    return experiment.summarise(algorithm, env_id, lr, seqs, metrics_lr)


def test_seed_sequence_reaches_where_it_says():
    returns, _ = seed_sequence(37)
    assert experiment.first_crossing(experiment.running_mean(returns), 475.0) == 37


def test_summarise_counts_the_seeds_that_reached_and_where():
    c = cell("reinforce", [30, NEVER, 50, 40])
    assert c["episodes_to_threshold"] == [30, None, 50, 40]
    assert c["steps_to_threshold"] == [300, None, 500, 400]
    assert c["seeds_reached"] == 3
    assert c["median_episodes_to_threshold"] == 45.0  # median of 30, 40, 50, inf
    assert c["median_steps_to_threshold"] == 450.0


@pytest.mark.parametrize(
    "reached, seeds, expected",
    [
        ([30, 40, 50, 60], 8, None),  # exactly half: the median is (60 + inf) / 2
        ([30, 40, 50, 60, 70], 8, 65.0),  # just over half
        ([30, 40], 4, None),
        ([30, 40, 50], 4, 45.0),
        ([30], 3, None),  # odd count: under half
        ([30, 40], 3, 40.0),  # just over half
        ([], 2, None),
    ],
)
def test_median_is_defined_only_when_more_than_half_the_seeds_reached(reached, seeds, expected):
    values = reached + [None] * (seeds - len(reached))
    assert experiment._median(values) == expected
    assert experiment._median(list(reversed(values))) == expected


def ratio_verdicts(ppo_reach, reinforce_reach, baseline_reach=(20, 20, 20, 20)):
    summary = {"CartPole-v1": [
        cell("ppo", ppo_reach), cell("reinforce", reinforce_reach),
        cell("reinforce_baseline", baseline_reach),
    ]}
    out = {}
    for c in experiment.claims(summary):
        if "claimed_ratio" in c:
            out["baseline" if "baseline" in c["claim"] else "reinforce"] = c
    return out


@pytest.mark.parametrize(
    "ppo_at, reinforce_at, verdict",
    [
        (20, 120, "held"),  # ratio 1/6, as claimed
        (40, 120, "held"),  # 1/3 = 2 x claimed: the edge of "about"
        (20, 250, "held in direction, stronger than claimed"),  # 0.08 < 1/12
        (60, 120, "held in direction, weaker than claimed"),  # 0.5
        (90, 100, "did not hold"),  # 0.9
        (100, 100, "did not hold"),
        (20, 240, "held"),  # exactly claimed / 2 = 1/12: still "about"
        (80, 100, "did not hold"),  # exactly 0.8: no longer "in direction"
    ],
)
def test_ratio_claim_verdict_follows_the_measured_ratio(ppo_at, reinforce_at, verdict):
    claim = ratio_verdicts([ppo_at] * 4, [reinforce_at] * 4)["reinforce"]
    np.testing.assert_allclose(claim["measured_ratio"], ppo_at / reinforce_at)
    assert claim["verdict"] == verdict
    assert claim["ppo_best"] == {"lr": 0.01, "median_episodes_to_threshold": float(ppo_at)}


def test_ratio_claim_at_exactly_half_the_seeds_is_bounded_by_the_budget_and_just_over_is_measured():
    ppo_at = [20] * 8
    half = ratio_verdicts(ppo_at, [120] * 4 + [NEVER] * 4)["reinforce"]
    assert half["measured_ratio"] is None and half["reinforce_best"] is None
    # the 4 censored seeds played 80 episodes: each needed at least 81, so REINFORCE's median
    # is at least (81 + 120) / 2 and the ratio at most 20 / 100.5 = 0.199 <= 2 x 1/6
    np.testing.assert_allclose(half["ratio_bound"]["upper"], 20 / 100.5)
    assert half["verdict"].startswith("held (ratio at most 0.199; REINFORCE did not reach")
    over = ratio_verdicts(ppo_at, [120] * 5 + [NEVER] * 3)["reinforce"]
    assert over["verdict"] == "held" and over["ratio_bound"] is None
    np.testing.assert_allclose(over["measured_ratio"], 20 / 120)
    # PPO censored: its median is at least (20 + 81) / 2, the ratio at least 50.5 / 120 > 1/3
    ppo_half = ratio_verdicts([20] * 4 + [NEVER] * 4, [120] * 8)["reinforce"]
    np.testing.assert_allclose(ppo_half["ratio_bound"]["lower"], 50.5 / 120)
    assert ppo_half["verdict"].startswith("did not hold as claimed")


@pytest.mark.parametrize(
    "ppo_at, reinforce_at, reinforce_episodes, verdict, bound",
    [
        ([20] * 4, [NEVER] * 4, 300, "held in direction, stronger than claimed", {"upper": 20 / 301}),
        ([20] * 4, [NEVER] * 4, 80, "held (ratio at most", {"upper": 20 / 81}),
        ([60] * 4, [NEVER] * 4, 80, "held in direction, as strong as claimed or weaker",
         {"upper": 60 / 81}),
        ([70] * 4, [NEVER] * 4, 80, "undecided: the ratio is at most", {"upper": 70 / 81}),
        ([NEVER] * 4, [90] * 4, 80, "did not hold (ratio at least", {"lower": 81 / 90}),
        ([NEVER] * 4, [200] * 4, 80, "did not hold as claimed", {"lower": 81 / 200}),
        ([NEVER] * 4, [300] * 4, 80, "undecided: the ratio is at least", {"lower": 81 / 300}),
        ([NEVER] * 4, [NEVER] * 4, 80, "undecided: neither PPO nor REINFORCE", None),
    ],
)
def test_ratio_claim_with_a_censored_side_decides_only_when_the_bound_does(
        ppo_at, reinforce_at, reinforce_episodes, verdict, bound):
    summary = {"CartPole-v1": [cell("ppo", ppo_at), cell("reinforce", reinforce_at, episodes=reinforce_episodes)]}
    (claim,) = [c for c in experiment.claims(summary) if "claimed_ratio" in c]
    assert claim["measured_ratio"] is None
    assert claim["verdict"].startswith(verdict), claim["verdict"]
    if bound is None:
        assert claim["ratio_bound"] is None
    else:
        ((side, value),) = bound.items()
        np.testing.assert_allclose(claim["ratio_bound"][side], value)


def test_ratio_claim_takes_each_algorithms_best_lr():
    summary = {"CartPole-v1": [
        cell("ppo", [60] * 4, lr=0.01), cell("ppo", [20] * 4, lr=0.1),
        cell("ppo", [NEVER] * 4, lr=1.0),
        cell("reinforce", [300] * 4, lr=0.01), cell("reinforce", [120] * 4, lr=0.1),
        cell("reinforce", [NEVER] * 4, lr=1.0),
    ]}
    (claim,) = [c for c in experiment.claims(summary) if "claimed_ratio" in c]
    assert claim["ppo_best"]["lr"] == 0.1 and claim["reinforce_best"]["lr"] == 0.1
    np.testing.assert_allclose(claim["measured_ratio"], 20 / 120)
    assert claim["verdict"] == "held"


def acrobot_seed(reaches):
    # Acrobot's threshold is -100: -500 episodes never reach it, -50 ones do at once
    return (np.full(40, -50.0) if reaches else np.full(40, -500.0)), 10 * np.arange(1, 41)


def test_aggressive_failure_holds_when_at_least_half_the_runs_fail():
    def acrobot_cell(num_failed, seeds=4):
        seqs = [acrobot_seed(i >= num_failed) for i in range(seeds)]
        return experiment.summarise(
            "reinforce", "Acrobot-v1", 1.0, seqs, {"diverged": np.zeros((seeds, 1), bool)}
        )

    def verdict(num_failed):
        claims = experiment.claims({"Acrobot-v1": [acrobot_cell(num_failed)]})
        return next(c for c in claims if c["claim"].startswith("Aggressive"))["verdict"]

    assert verdict(2).startswith("failure held on Acrobot (2/4 runs never reached -100)")
    assert verdict(3).startswith("failure held on Acrobot (3/4 runs")
    assert verdict(1).startswith("did not hold on Acrobot (1/4 runs failed)")
    assert "non-finite) in 0/4 REINFORCE runs" in verdict(2)


@pytest.mark.parametrize(
    "cartpole_reach, verdict",
    [
        ([30, 30, NEVER, NEVER], "held"),  # exactly half reached
        ([30, 30, 30, NEVER], "held"),
        ([30, NEVER, NEVER, NEVER], "did not hold (1/4 runs reached 475)"),
    ],
)
def test_cartpole_aggressive_claim_holds_when_at_least_half_the_runs_reach(
    cartpole_reach, verdict
):
    summary = {"CartPole-v1": [
        cell("reinforce", cartpole_reach, lr=0.1), cell("reinforce", [NEVER] * 4, lr=0.01),
    ]}
    claim = next(c for c in experiment.claims(summary) if "still finds" in c["claim"])
    assert (claim["reached"], claim["runs"]) == (4 - cartpole_reach.count(NEVER), 4)
    assert claim["verdict"] == verdict


# --- censored verdicts: every branch's whole sentence, and each boundary ----------------------

WHY = ("{} did not reach the threshold in more than half the seeds at any lr, so its median is "
       "known only to exceed its budget")


def censored_claim(ppo_at, reinforce_at, ppo_episodes=80, reinforce_episodes=80):
    summary = {"CartPole-v1": [cell("ppo", ppo_at, episodes=ppo_episodes),
                               cell("reinforce", reinforce_at, episodes=reinforce_episodes)]}
    (claim,) = [c for c in experiment.claims(summary) if "claimed_ratio" in c]
    return claim


@pytest.mark.parametrize(
    "ppo_at, reinforce_at, ppo_episodes, reinforce_episodes, expected",
    [
        # REINFORCE censored at 239 episodes: its median is at least 240. CartPole's claim is 1/6.
        ([20] * 4, [NEVER] * 4, 80, 239, "held (ratio at most 0.0833; " + WHY.format("REINFORCE") + ")"),
        ([20] * 4, [NEVER] * 4, 80, 259, "held in direction, stronger than claimed (ratio below "
         "0.0769; " + WHY.format("REINFORCE") + ")"),
        ([80] * 4, [NEVER] * 4, 80, 239, "held (ratio at most 0.333; " + WHY.format("REINFORCE") + ")"),
        # above 2 x claimed and below 0.8: every ratio it allows is held in direction
        ([100] * 4, [NEVER] * 4, 80, 239, "held in direction, as strong as claimed or weaker "
         "(ratio at most 0.417; " + WHY.format("REINFORCE") + ")"),
        ([191] * 4, [NEVER] * 4, 80, 239, "held in direction, as strong as claimed or weaker "
         "(ratio at most 0.796; " + WHY.format("REINFORCE") + ")"),
        # 192 / 240 = 0.8 allows 'did not hold'
        ([192] * 4, [NEVER] * 4, 80, 239, "undecided: the ratio is at most 0.8, which allows any "
         "verdict (" + WHY.format("REINFORCE") + ")"),
        # PPO censored: its median is at least episodes + 1.
        ([NEVER] * 4, [100] * 4, 79, 80, "did not hold (ratio at least 0.8; " + WHY.format("PPO") + ")"),
        ([NEVER] * 4, [100] * 4, 78, 80, "did not hold as claimed: weaker than claimed, if at all "
         "(ratio at least 0.79; " + WHY.format("PPO") + ")"),
        ([NEVER] * 4, [120] * 4, 39, 80, "undecided: the ratio is at least 0.333, which allows any "
         "verdict (" + WHY.format("PPO") + ")"),
        ([NEVER] * 4, [NEVER] * 4, 80, 80, "undecided: neither PPO nor REINFORCE reached the "
         "threshold in more than half the seeds at any lr"),
    ],
)
def test_censored_verdicts_are_these_sentences_with_their_boundaries(
        ppo_at, reinforce_at, ppo_episodes, reinforce_episodes, expected):
    """Boundaries by hand: 20/240 = 1/12 = claimed/2 is not 'stronger'; 80/240 = 1/3 = 2 x
    claimed still held; 191/240 < 0.8 is held in direction and 192/240 = 0.8 undecided; 80/100 =
    0.8 is 'did not hold'; 40/120 = 2 x claimed is undecided."""
    claim = censored_claim(ppo_at, reinforce_at, ppo_episodes, reinforce_episodes)
    assert claim["verdict"] == expected


def test_ratio_claims_compare_ppo_with_each_reinforce_variant_that_ran():
    both = ratio_verdicts([20] * 4, [120] * 4, baseline_reach=[40] * 4)
    np.testing.assert_allclose(both["reinforce"]["measured_ratio"], 20 / 120)
    np.testing.assert_allclose(both["baseline"]["measured_ratio"], 20 / 40)
    assert "REINFORCE + baseline" in both["baseline"]["claim"]
    # without plain REINFORCE's cells the baseline variant is still compared
    summary = {"CartPole-v1": [cell("ppo", [20] * 4), cell("reinforce_baseline", [40] * 4)]}
    (claim,) = [c for c in experiment.claims(summary) if "claimed_ratio" in c]
    assert "REINFORCE + baseline" in claim["claim"]
    assert claim["env_id"] == "CartPole-v1" and claim["claimed_ratio"] == 1 / 6
    np.testing.assert_allclose(claim["measured_ratio"], 0.5)


def acrobot_reaching_at(episode):
    """An Acrobot seed whose previous-20 mean first reaches -100 at `episode` (1-based): e - 18
    episodes of -500, then -50s. The window at episode e holds max(0, (e - 18) - (e - 20)) = 2
    returns of -500 and 18 of -50: mean -95 >= -100; one episode earlier it holds 3: -120."""
    returns = np.concatenate([np.full(episode - 18, -500.0), np.full(40, -50.0)])
    return returns, 10 * np.arange(1, len(returns) + 1)


def test_acrobot_seed_reaches_where_it_says():
    returns, _ = acrobot_reaching_at(30)
    assert experiment.first_crossing(experiment.running_mean(returns, 20), -100.0) == 30


def test_the_two_ratio_claims_are_the_notes_sentences_with_their_ratios():
    def acrobot(algorithm, episode):
        seqs = [acrobot_reaching_at(episode) for _ in range(4)]
        return experiment.summarise(algorithm, "Acrobot-v1", 0.01, seqs,
                                    {"diverged": np.zeros((4, 1), bool)})

    summary = {"CartPole-v1": [cell("ppo", [20] * 4), cell("reinforce", [120] * 4)],
               "Acrobot-v1": [acrobot("ppo", 30), acrobot("reinforce", 360)]}
    ratio_claims = {c["env_id"]: c for c in experiment.claims(summary) if "claimed_ratio" in c}
    cartpole, acro = ratio_claims["CartPole-v1"], ratio_claims["Acrobot-v1"]
    assert cartpole["claim"] == ("CartPole: PPO reaches 475 in about 1/6 of REINFORCE's episodes "
                                 "(vs REINFORCE)")
    assert acro["claim"] == ("Acrobot: PPO (eps 0.03) reaches -100 in about 1/12 of REINFORCE's "
                             "env steps (vs REINFORCE)")
    assert acro["claimed_ratio"] == 1 / 12
    # env steps, not episodes: 300 / 3600 = 1/12 exactly
    assert acro["ppo_best"] == {"lr": 0.01, "median_steps_to_threshold": 300.0}
    np.testing.assert_allclose(acro["measured_ratio"], 1 / 12)
    assert acro["verdict"] == "held"


def aggressive_claim(cells):
    claims = experiment.claims({"Acrobot-v1": cells})
    return next(c for c in claims if c["claim"].startswith("Aggressive"))


def acrobot_lr1_cell(algorithm, failed, seeds, diverged=0):
    seqs = [acrobot_seed(i >= failed) for i in range(seeds)]
    flags = np.zeros((seeds, 1), bool)
    flags[:diverged] = True
    return experiment.summarise(algorithm, "Acrobot-v1", 1.0, seqs, {"diverged": flags})


def test_aggressive_claim_is_these_sentences_and_counts_only_reinforce_runs():
    ppo_fails = acrobot_lr1_cell("ppo", failed=4, seeds=4)  # PPO at lr 1.0 is not REINFORCE
    claim = aggressive_claim([acrobot_lr1_cell("reinforce", failed=2, seeds=4), ppo_fails])
    assert claim["claim"] == "Aggressive REINFORCE (lr 1.0) fails; in the notes it overflowed on Acrobot"
    assert (claim["runs"], claim["nonfinite"], claim["failed_to_reach_threshold"]) == (4, 0, 2)
    assert claim["verdict"] == (
        "failure held on Acrobot (2/4 runs never reached -100); numerical divergence (non-finite) "
        "in 0/4 REINFORCE runs at lr 1.0 (the notes' overflow did not occur: log-softmax is "
        "stable, so the policy saturates instead)")
    diverged = aggressive_claim([acrobot_lr1_cell("reinforce_baseline", failed=3, seeds=4, diverged=1)])
    assert diverged["nonfinite"] == 1
    assert diverged["verdict"] == (
        "failure held on Acrobot (3/4 runs never reached -100); numerical divergence (non-finite) "
        "in 1/4 REINFORCE runs at lr 1.0, each flagged and isolated")


def test_aggressive_failure_needs_half_the_runs_not_a_third():
    verdict = aggressive_claim([acrobot_lr1_cell("reinforce", failed=1, seeds=3)])["verdict"]
    assert verdict.startswith("did not hold on Acrobot (1/3 runs failed)")


def test_summarise_final_return_is_the_last_running_mean_and_an_empty_seed_is_nan():
    """Seed 0: five 0s then five 500s, so its last previous-20 mean is 2500 / 10 = 250 (the one
    before it 2000 / 9). Seed 1 finished no episode: final NaN, left out of the mean; it would
    have needed at least one step and one episode more than it had (1 and 1)."""
    returns = np.concatenate([np.zeros(5), np.full(5, 500.0)])
    seqs = [(returns, 10 * np.arange(1, 11)), (np.zeros(0), np.zeros(0, int))]
    metrics = {"diverged": np.zeros((2, 3), bool),
               "entropy": np.array([[0.9, 0.6, 0.5], [0.7, 0.4, 0.25]])}
    c = experiment.summarise("reinforce", "CartPole-v1", 0.1, seqs, metrics)
    assert c["final_return"][0] == 250.0 and np.isnan(c["final_return"][1])
    assert c["mean_final_return"] == 250.0
    assert c["total_episodes"] == [10, 0]
    assert c["final_entropy"] == [0.5, 0.25]
    assert (c["algorithm"], c["env_id"], c["learning_rate"], c["threshold"]) == (
        "reinforce", "CartPole-v1", 0.1, 475.0)
    # neither reached: each counts as reaching just after its budget, 11 and 1 episodes, at
    # env steps 101 and 1
    assert c["median_episodes_to_threshold_at_least"] == 6.0
    assert c["median_steps_to_threshold_at_least"] == 51.0


def test_summarise_censored_bounds_use_a_reaching_seeds_own_step():
    """Two seeds reach at episode 37 (env step 370, the 37th entry of `at`), one never does in
    80 episodes (at least 81 episodes, 801 steps): the bounds are the medians 37 and 370."""
    seqs = [seed_sequence(37), seed_sequence(37), seed_sequence(NEVER)]
    c = experiment.summarise("ppo", "CartPole-v1", 0.01, seqs, {"diverged": np.zeros((3, 1), bool)})
    assert c["steps_to_threshold"] == [370, 370, None]
    assert c["median_episodes_to_threshold_at_least"] == 37.0
    assert c["median_steps_to_threshold_at_least"] == 370.0
    assert c["final_entropy"] is None


def test_cartpole_aggressive_claim_is_its_sentence_and_needs_half_the_runs_not_a_third():
    summary = {"CartPole-v1": [cell("reinforce", [30, NEVER, NEVER], lr=1.0)]}
    claim = next(c for c in experiment.claims(summary) if "still finds" in c["claim"])
    assert claim["claim"] == ("CartPole: plain REINFORCE with an aggressive lr (0.1, 1.0) still "
                              "finds the optimum")
    assert claim["verdict"] == "did not hold (1/3 runs reached 475)"


def test_summarise_reports_each_seeds_divergence_flag_and_the_curve_band():
    seqs = [seed_sequence(30), seed_sequence(40)]
    flags = np.array([[False, True], [False, False]])  # seed 0 diverged in the last iteration
    c = experiment.summarise("reinforce", "CartPole-v1", 0.01, seqs, {"diverged": flags})
    assert c["diverged"] == [True, False] and c["num_diverged"] == 1
    # both seeds' curves on episodes 1..91 (the shorter seed played 30 - 19 + 80 = 91): 0 at
    # the first episode, 500 at the last (each window of 20 is all 500s by then)
    assert c["curve"]["episodes"] == list(range(1, 92))
    assert c["curve"]["mean"][0] == 0.0 and c["curve"]["mean"][-1] == 500.0


@pytest.mark.timeout(300)
def test_overlapped_grids_give_the_serial_results_and_reuse_stored_ones(tmp_path):
    """The quick run dispatches each grid as soon as it is compiled (jax runs it asynchronously);
    its metrics must be the serial run's bit for bit, in the cells' order, and a stored grid
    is loaded, not run again."""
    import jax

    from rljax.algos import q_learning
    from tests.tiny import tiny_config

    # the cheapest program to build; one shape for both cells (compiled once, then loaded from
    # the suite's cache)
    cells = [(q_learning, [tiny_config("q_learning", learning_rate=lr) for lr in (0.1, 0.5)]),
             (q_learning, [tiny_config("q_learning", learning_rate=lr) for lr in (0.2, 0.9)])]
    key = jax.random.key(3)
    serial = [experiment.run_grid(m, c, key, 2) for m, c in cells]  # one grid at a time
    overlapped = experiment.run_grids(cells, key, 2, 3, str(tmp_path), print, overlap=True)
    assert [len(g) for g in overlapped] == [4, 4] and not any(g[3] for g in overlapped)
    for (want, *_), (got, compile_s, run_s, _) in zip(serial, overlapped):
        assert want.keys() == got.keys() and compile_s > 0 and run_s > 0
        chex.assert_trees_all_equal(got, want)
    logged = []
    again = experiment.run_grids(cells, key, 2, 3, str(tmp_path), logged.append, overlap=True)
    assert all(g[3] for g in again) and len(logged) == 2 and all("reusing" in m for m in logged)
    for (want, *_), (got, *_) in zip(serial, again):
        chex.assert_trees_all_equal(got, want)


@pytest.mark.timeout(300)
def test_grids_run_side_by_side_on_two_devices_with_the_same_results():
    """With 2 CPU devices each grid goes to the device with fewer env steps queued, and a
    grid's metrics are the same bits on either device (a fresh process: the device count is
    fixed when jax starts)."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, "-m", "tests.grid_devices_worker"], cwd=root,
                          env={**os.environ, "PYTHONPATH": str(root)}, capture_output=True,
                          text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["devices"] == [0, 1, 1, 1]
    assert result["same_on_the_other_device"] == [True, True]


def test_the_quick_report_says_how_it_differs_from_the_full_grid():
    summary = {"CartPole-v1": [cell("ppo", [30, 40, 50]), cell("reinforce", [60, 70, NEVER])]}
    results = {"num_seeds": 3, "budgets": {"CartPole-v1/ppo": 100_000}, "summary": summary,
               "claims": experiment.claims(summary), "grid_s": 1.0, "compile_s": 0.5,
               "run_s": 0.5, "machine": "m", "wall_s": 1.0, "reused": False}
    quick = experiment.report_markdown({**results, "quick": True})
    full = experiment.report_markdown({**results, "quick": False})
    assert "This is the quick run: 3 seeds per cell instead of 8" in quick
    assert "CartPole-v1/reinforce: 400,000" in quick and "Acrobot-v1/ppo: 200,000" in quick
    assert "quick run" not in full
    assert "compile 0 s, run 0 s" in full and "overlap" not in full
    overlapped = experiment.report_markdown({**results, "quick": True, "overlap": True})
    assert "each grid ran while the next compiled, so their run times overlap" in overlapped
    assert "run 0 s" not in overlapped and "side by side" not in overlapped
    two = experiment.report_markdown({**results, "quick": True, "overlap": True, "devices": 2})
    assert "so their run times overlap; grids ran side by side on 2 devices)" in two


def test_only_rljax_algorithms_get_stored_programs(monkeypatch):
    """A stored program's key covers rljax's source only: a grid of another module's train
    (a user's algorithm, which may change between runs) is compiled directly every time."""
    import types

    import jax

    from rljax.runtime import cache
    from rljax.algos import q_learning
    from tests.tiny import tiny_config

    stored = []
    real = cache.compile_stored
    monkeypatch.setattr(cache, "compile_stored",
                        lambda fn, args, spec, **options: stored.append(spec["module"])
                        or real(fn, args, spec, **options))
    user = types.ModuleType("user_algo")
    user.train = q_learning.train
    configs = [tiny_config("q_learning", learning_rate=lr) for lr in (0.1, 0.5)]
    for module in (q_learning, user):
        compiled, args, _ = experiment.compile_grid(module, configs, jax.random.key(0), 2)
        assert np.asarray(compiled(*args)["env_steps"]).shape[:2] == (2, 2)
    assert stored == ["rljax.algos.q_learning"]
