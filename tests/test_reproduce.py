"""`rljax reproduce --quick`, the Quick start's main job, end to end at tiny budgets: the grid it
builds (each cell's algorithm, env and config: the notes' REINFORCE, PPO's per-env clip), the
files it writes, and a report whose claims all carry a verdict. The budgets are shrunk (the
quick run's own take a minute or two); everything else is the command as a user runs it."""

from __future__ import annotations

import json

import pytest

from rljax import cli
from rljax.algos import ppo, reinforce
from rljax.tools import lecture

TINY_BUDGETS = {
    ("CartPole-v1", "reinforce"): 8 * 500,  # one update of the notes' 8 episodes
    ("CartPole-v1", "ppo"): 2 * 512,
    ("Acrobot-v1", "reinforce"): 8 * 500,
    ("Acrobot-v1", "ppo"): 2 * 512,
}


def test_the_grid_is_the_notes_experiment():
    cells = lecture.grid_cells(tuple(lecture.ENVS), lecture.ALGORITHMS, lecture.QUICK_BUDGETS)
    assert [(env, algorithm) for env, algorithm, _, _ in cells] == [
        (env, algorithm) for env in ("CartPole-v1", "Acrobot-v1")
        for algorithm in ("reinforce", "reinforce_baseline", "ppo")]
    for env_id, algorithm, module, configs in cells:
        assert [c.learning_rate for c in configs] == [0.01, 0.1, 1.0]
        for config in configs:
            assert config.env_id == env_id
            budget = lecture.QUICK_BUDGETS[(env_id, "ppo" if algorithm == "ppo" else "reinforce")]
            assert config.total_timesteps == budget
            if algorithm == "ppo":
                assert module is ppo
                # the notes' per-env clip: 0.2 on CartPole, 0.03 on Acrobot
                assert config.clip_eps == {"CartPole-v1": 0.2, "Acrobot-v1": 0.03}[env_id]
                assert config == ppo.Config(env_id=env_id, total_timesteps=budget,
                                            learning_rate=config.learning_rate,
                                            clip_eps=config.clip_eps)
            else:
                assert module is reinforce
                # the notes' REINFORCE: 8 episodes per update, no entropy bonus, no bootstrap,
                # Adam, the baseline only in its own cell
                assert (config.num_envs, config.ent_coef, config.bootstrap_truncation,
                        config.optimizer) == (8, 0.0, False, "adam")
                assert config.baseline == ("value" if algorithm == "reinforce_baseline" else "none")


def test_the_grid_gives_the_reinforce_cells_the_optimizer_asked_for():
    cells = lecture.grid_cells(tuple(lecture.ENVS), lecture.ALGORITHMS, lecture.QUICK_BUDGETS,
                               reinforce_optimizer="sgd")
    optimizers = {(env, algorithm): {c.optimizer for c in configs}
                  for env, algorithm, _, configs in cells if algorithm != "ppo"}
    assert optimizers and all(found == {"sgd"} for found in optimizers.values()), optimizers


@pytest.mark.timeout(600)
def test_reproduce_quick_writes_the_report_json_and_figures(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(lecture.report, "QUICK_BUDGETS", TINY_BUDGETS)
    out = tmp_path / "reproduce-quick"
    assert cli.main(["reproduce", "--quick", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"written to {out}: report.md, seed_experiment.json" in printed
    assert sorted(p.name for p in out.iterdir()) == [
        "report.md", "seed_experiment.json", "seed_experiment_Acrobot-v1.png",
        "seed_experiment_CartPole-v1.png"]
    result = json.loads((out / "seed_experiment.json").read_text())
    assert result["quick"] is True and result["num_seeds"] == lecture.QUICK_SEEDS
    assert result["learning_rates"] == [0.01, 0.1, 1.0]
    assert result["budgets"] == {f"{env}/{algo}": steps for (env, algo), steps in TINY_BUDGETS.items()}
    assert sorted(result["timings"]) == sorted(
        f"{env}/{algo}" for env in lecture.ENVS for algo in lecture.ALGORITHMS)
    assert len(result["claims"]) == 6
    for claim in result["claims"]:
        assert claim["verdict"], claim  # held, did not hold, or undecided with its reason
        assert claim["claim"] in result["markdown"]
    assert (out / "report.md").read_text() == result["markdown"]
    # a second run into the same folder is refused, so nothing a user saved is overwritten
    assert cli.main(["reproduce", "--quick", "--out", str(out)]) == 2
    assert "exists; pass --overwrite to replace it" in capsys.readouterr().err
    assert (out / "report.md").read_text() == result["markdown"]
