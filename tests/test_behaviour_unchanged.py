"""Every algorithm's default Config, at a small budget and a fixed seed, gives the metrics,
final parameters and evaluation returns stored before the package was restructured
(tests/data/behaviour_digest.json, written by `python -m benchmarks.behaviour_digest --write`
at the commit before the move, under the suite's XLA flags). The benchmark compares bit for
bit, default budgets included; here to a tolerance, so a machine with other CPU kernels passes."""

from __future__ import annotations

import json

import chex
import numpy as np
import pytest

from benchmarks import behaviour_digest

STORED = json.loads(behaviour_digest.STORE.read_text())
# the record made under this process's XLA flags (the suite's -O0), else XLA's defaults'
SHORT = STORED.get(behaviour_digest.set_name("short"), STORED["short"])


def as_floats(hex_values: list[str]) -> np.ndarray:
    return np.array([float.fromhex(v) for v in hex_values])


@pytest.mark.parametrize("name", behaviour_digest.ALGORITHMS)
def test_short_default_run_gives_the_stored_metrics(name):
    stored = SHORT[name]
    fresh = behaviour_digest.run_one(name, stored["overrides"])
    assert sorted(fresh["metrics"]) == sorted(stored["metrics"])
    chex.assert_trees_all_close(
        {k: as_floats(v) for k, v in fresh["metrics"].items()},
        {k: as_floats(v) for k, v in stored["metrics"].items()},
        rtol=1e-4, atol=1e-6,
    )
    # a greedy episode's length can move by a step where the last bits do (another CPU's kernels)
    chex.assert_trees_all_close(as_floats(fresh["eval_returns"]), as_floats(stored["eval_returns"]),
                                rtol=0.02)


def test_the_comparison_reports_a_changed_metric():
    stored = STORED["short"]["q_learning"]
    changed = json.loads(json.dumps(stored))
    changed["metrics"]["episode_return"][-1] = float.hex(float.fromhex(stored["metrics"]["episode_return"][-1]) + 1.0)
    assert behaviour_digest.differences({"short": {"q_learning": stored}},
                                        {"short": {"q_learning": changed}}) == [
        "short/q_learning: metric episode_return differs"]
