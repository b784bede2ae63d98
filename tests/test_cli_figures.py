"""The figures the command line prints and saves, recomputed without the command line: summary.json
against metrics.csv (read with the csv module) and against `algo.evaluate` on the run's final
states, and `rljax eval`'s per-seed means against `algo.evaluate` on the same keys (issue 34)."""

from __future__ import annotations

import csv
import json
import re

import jax
import numpy as np
import pytest

from rljax import cli
from rljax.algos import ppo
from rljax.runtime import checkpoint
from tiny import tiny_flags

SEEDS = 2
EVAL_EPISODES = 3


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    folder = tmp_path_factory.mktemp("figures") / "run"
    assert cli.main(["train", "ppo", "--seeds", str(SEEDS), "--seed", "4", "--eval-episodes",
                     str(EVAL_EPISODES), "--no-progress", "--out", str(folder),
                     *tiny_flags("ppo")]) == 0
    return folder


def greedy_returns(folder, seed: int, episodes: int) -> np.ndarray:
    """[seeds, episodes]: `ppo.evaluate` of each seed's final state (from the checkpoint), on the
    evaluation keys the command line documents: split(key(seed + 10007), seeds)."""
    saved = checkpoint.load(folder / "checkpoint.msgpack")
    keys = jax.random.split(jax.random.key(seed + 10_007), SEEDS)
    return np.asarray(jax.vmap(lambda k, s: ppo.evaluate(k, saved.config, s, episodes))(keys, saved.state))


def test_summary_figures_equal_those_recomputed_from_metrics_csv(trained):
    summary = json.loads((trained / "summary.json").read_text())
    with open(trained / "metrics.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    config = checkpoint.load(trained / "checkpoint.msgpack").config
    seeds = sorted({int(r["seed"]) for r in rows})
    assert seeds == list(range(SEEDS)) == list(range(summary["seeds"]))
    last = {s: max((r for r in rows if int(r["seed"]) == s), key=lambda r: int(r["iteration"]))
            for s in seeds}
    assert all(int(r["iteration"]) == config.num_iterations - 1 for r in last.values())
    assert summary["env_steps_total"] == sum(int(r["env_steps"]) for r in last.values()) \
        == SEEDS * config.num_iterations * config.steps_per_iteration
    assert summary["diverged_seeds"] == sum(int(float(r["diverged"])) for r in last.values())
    per_seed = greedy_returns(trained, 4, EVAL_EPISODES).mean(axis=1)
    np.testing.assert_allclose(summary["eval_return_per_seed"], per_seed, rtol=1e-6)
    assert summary["eval_return_mean"] == pytest.approx(float(np.mean(per_seed)))
    assert summary["eval_episodes"] == EVAL_EPISODES


def test_eval_prints_the_returns_algo_evaluate_gives_on_the_same_keys(trained, capsys):
    assert cli.main(["eval", str(trained), "--episodes", "4", "--seed", "9"]) == 0
    printed = capsys.readouterr().out
    means = [float(m) for m in re.findall(r"seed \d+: mean return (-?[\d.]+) over 4 episodes", printed)]
    expected = greedy_returns(trained, 9, 4).mean(axis=1)
    assert len(means) == SEEDS
    np.testing.assert_allclose(means, expected, atol=0.005)  # printed to two decimals
    assert f"mean {expected.mean():.2f}," in printed
