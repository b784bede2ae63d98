"""README's figures against the results files they are quoted from, and the provenance block
(rljax.machine.provenance) that every results file carries.

To re-point a figure after regenerating results, edit its row in FIGURES: where it sits in
README (a table cell by table, row and column, or a phrase), the JSON values it shows
("file.json:path.to.value", with `list[key=value,...]` picking the one row of a list that
matches) and how they are formatted.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any, Callable, NamedTuple

import pytest

import rljax
from rljax import machine

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
RESULTS = ROOT / "results"


# ---------------------------------------------------------------------------------------------
# Reading README's tables and the results files
# ---------------------------------------------------------------------------------------------


class Cell(NamedTuple):
    """A README table cell: the table whose header row starts with `table`, the row whose
    first cells are `row`, the column headed `column`."""

    table: str
    row: tuple[str, ...]
    column: str


class Figure(NamedTuple):
    """README shows `format(*values of keys)` at `where` (a Cell, or None: a phrase anywhere)."""

    where: Cell | None
    keys: tuple[str, ...]
    format: str | Callable[..., str]

    def text(self) -> str:
        values = [value_at(key) for key in self.keys]
        if callable(self.format):
            return self.format(*values)
        return self.format.format(*values)


def split_cells(line: str) -> list[str]:
    return [cell.strip() for cell in line.strip().strip("|").split("|")]


def readme_tables() -> list[tuple[str, list[str], list[list[str]]]]:
    """(header line, header cells, rows of cells) of every markdown table in README."""
    tables, lines = [], README.read_text().splitlines()
    i = 0
    while i < len(lines):
        if lines[i].startswith("|") and i + 1 < len(lines) and lines[i + 1].startswith("|---"):
            header, rows, i = lines[i], [], i + 2
            while i < len(lines) and lines[i].startswith("|"):
                rows.append(split_cells(lines[i]))
                i += 1
            tables.append((header, split_cells(header), rows))
        else:
            i += 1
    return tables


def readme_cell(cell: Cell) -> str:
    """The text of one README table cell; fails unless table, row and column are unique."""
    tables = [t for t in readme_tables() if t[0].startswith(cell.table)]
    assert len(tables) == 1, f"{len(tables)} README tables start with {cell.table!r}"
    _, header, rows = tables[0]
    assert header.count(cell.column) == 1, f"column {cell.column!r} not once in {header}"
    matches = [r for r in rows if tuple(r[: len(cell.row)]) == cell.row]
    assert len(matches) == 1, f"{len(matches)} rows {cell.row} in the table {cell.table!r}"
    return matches[0][header.index(cell.column)]


def _segments(path: str) -> list[str]:
    """Split "a.b[k=0.01].c" on the dots outside brackets."""
    parts, depth, current = [], 0, ""
    for char in path:
        depth += {"[": 1, "]": -1}.get(char, 0)
        if char == "." and depth == 0:
            parts.append(current)
            current = ""
        else:
            current += char
    return parts + [current]


def _literal(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def value_at(key: str) -> Any:
    """The value at "file.json:path" under results/ (see the module docstring)."""
    name, _, path = key.partition(":")
    file = RESULTS / name
    if not file.is_file():
        pytest.skip(f"results/{name} does not exist yet (regenerate it)")
    value = json.loads(file.read_text())
    for segment in _segments(path):
        match = re.fullmatch(r"(.*)\[(.*)\]", segment)
        if match:
            value = value[match.group(1)] if match.group(1) else value
            wanted = dict(pair.split("=", 1) for pair in match.group(2).split(","))
            rows = [r for r in value
                    if all(r.get(k) == _literal(v) for k, v in wanted.items())]
            assert len(rows) == 1, f"{len(rows)} rows match [{match.group(2)}] in {key}"
            value = rows[0]
        elif isinstance(value, list):
            value = value[int(segment)]
        else:
            value = value[segment]
    return value


# ---------------------------------------------------------------------------------------------
# How README formats numbers
# ---------------------------------------------------------------------------------------------


def rate(value: float) -> str:
    """Steps per second as README writes them: 57k, 770k, 1.38M, 11.8M."""
    if value >= 1e7:
        return f"{value / 1e6:.1f}M"
    if value >= 1e6:
        return f"{value / 1e6:.2f}M"
    return f"{value / 1e3:.0f}k"


def mean_ci(mean: float, low: float, high: float) -> str:
    return f"{mean:.1f} [{low:.1f}, {high:.1f}]"


def of_seeds(count: int, seeds: int) -> str:
    return f"{count}/{seeds}"


def median(value: float | None) -> str:
    return "-" if value is None else f"{value:,.0f}"


def mean_std(values: list[float]) -> str:
    mean = sum(values) / len(values)
    std = (sum((v - mean) ** 2 for v in values) / len(values)) ** 0.5  # numpy's default ddof 0
    return f"{mean:.3f} ± {std:.3f}"


def count_at_least(values: list[float], threshold: float = 500.0) -> int:
    return sum(v >= threshold for v in values)


# ---------------------------------------------------------------------------------------------
# The figures README quotes
# ---------------------------------------------------------------------------------------------

PARITY = "| precision | env | policy | transitions |"
THROUGHPUT = "| env | N | rljax | gymnax |"
ALGORITHMS = "| algorithm | module | measured"
PPO = "| env | mean | min | max | IQM [95% CI] | rljax steps/s"
REINFORCE = "| env | variant | mean |"
EXPERIMENT = "| env | algorithm | lr |"
DQN = "| env | mean | min | max | IQM [95% CI] | PureJaxRL mean |"
DQN_SPEED = "| CartPole-v1 env steps/s |"
Q_LEARNING = "| map (slippery) |"
SWEEP = "| algorithm | seeds | 1 device |"


def parity_figures() -> list[Figure]:
    figures = []
    for precision in ("float32", "float64"):
        for env_id, policies in (("CartPole-v1", ("random", "balancing")),
                                 ("Acrobot-v1", ("random", "swinging"))):
            for policy in policies:
                row = f"env_parity.json:rows[precision={precision},env_id={env_id},policy={policy}]"
                for column, field, fmt in (
                    ("transitions", "transitions", "{}"), ("terminated", "terminated", "{}"),
                    ("truncated", "truncated", "{}"),
                    ("max abs obs error", "max_obs_abs_error", "{:.2g}"),
                    ("max relative state error", "max_state_rel_error", "{:.2g}"),
                ):
                    figures.append(Figure(Cell(PARITY, (precision, env_id, policy), column),
                                          (f"{row}.{field}",), fmt))
    figures.append(Figure(None, ("env_parity.json:rows.0.transitions",),
                          lambda n: f"both stepped with the same action, {n:,} transitions per "
                                    "policy"))
    return figures


def throughput_figures() -> list[Figure]:
    columns = {"rljax": "rljax", "gymnax": "gymnax", "Gymnasium SyncVectorEnv": "gymnasium-sync",
               "Gymnasium CartPoleVectorEnv": "gymnasium-vector"}
    ratios = {"rljax / gymnax": ("gymnax", lambda a, b: f"{a / b:.2f}x"),
              "rljax / Sync": ("gymnasium-sync", lambda a, b: f"{a / b:.0f}x"),
              "rljax / VectorEnv": ("gymnasium-vector", lambda a, b: f"{a / b:.2g}x")}
    figures = []
    for env_id in ("CartPole-v1", "Acrobot-v1"):
        for n in (1, 64, 1024, 4096):
            def at(impl):
                return (f"env_throughput.json:results[env_id={env_id},impl={impl},num_envs={n}]"
                        ".steps_per_second")

            row = (env_id, str(n))
            for column, impl in columns.items():
                if impl != "gymnasium-vector" or env_id == "CartPole-v1":  # no numpy Acrobot
                    figures.append(Figure(Cell(THROUGHPUT, row, column), (at(impl),), rate))
            for column, (impl, fmt) in ratios.items():
                if impl != "gymnasium-vector" or env_id == "CartPole-v1":
                    figures.append(Figure(Cell(THROUGHPUT, row, column),
                                          (at("rljax"), at(impl)), fmt))
    figures.append(Figure(None, ("env_throughput.json:machine.load_average_1_5_15min.0",
                                 "env_throughput.json:machine.load_average_at_end.0"),
                          "1-minute load average {:.1f} at the start, {:.1f} at the end"))
    return figures


def algorithm_figures() -> list[Figure]:
    measured = "measured (8 seeds, greedy evaluation, 100 episodes per seed)"
    return [
        Figure(Cell(ALGORITHMS, ("PPO (clip, KL penalty, none)",), measured),
               ("ppo_CartPole-v1.json:greedy_eval.mean",
                "ppo_CartPole-v1.json:greedy_eval.num_seeds_at_500",
                "ppo_Acrobot-v1.json:greedy_eval.mean",
                "ppo_CartPole-v1.json:config.total_timesteps"),
               lambda c, n, a, t: f"CartPole-v1 {c:.1f} ({n}/8 seeds 500), Acrobot-v1 {a:.1f}, "
                                  f"{t // 1000}k steps"),
        Figure(Cell(ALGORITHMS, ("REINFORCE (+ learned baseline)",), measured),
               ("reinforce_CartPole-v1.json:runs.value.mean",
                "reinforce_Acrobot-v1.json:runs.value.mean",
                "reinforce_CartPole-v1.json:runs.none.mean",
                "reinforce_Acrobot-v1.json:runs.none.mean",
                "reinforce_CartPole-v1.json:runs.value.config.total_timesteps"),
               lambda c, a, pc, pa, t: f"with baseline: CartPole-v1 {c:.1f}, Acrobot-v1 {a:.1f} "
                                       f"(plain: {pc:.1f}, {pa:.1f}), {t // 10**6}M step slots"),
        Figure(Cell(ALGORITHMS, ("DQN (double, Huber options)",), measured),
               ("dqn_CartPole-v1.json:rljax.eval_returns_per_seed_mean.mean",
                "dqn_CartPole-v1.json:rljax.eval_returns_per_seed_mean.per_run",
                "dqn_Acrobot-v1.json:rljax.eval_returns_per_seed_mean.mean",
                "dqn_CartPole-v1.json:config.total_timesteps"),
               lambda c, runs, a, t: f"CartPole-v1 {c:.1f} ({count_at_least(runs)}/{len(runs)} "
                                     f"seeds 500), Acrobot-v1 {a:.1f}, {t // 1000}k steps"),
        Figure(Cell(ALGORITHMS, ("tabular Q-learning",), measured),
               ("q_learning.json:results.4x4.learned_success_exact",
                "q_learning.json:results.4x4.optimal_policy_success_exact",
                "q_learning.json:results.4x4.learned_policy_optimal"),
               lambda learned, star, optimal: "FrozenLake-v1 4x4 slippery: greedy P(goal) "
               f"{sum(learned) / len(learned):.3f} (Q*'s policy: {star:.3f}), "
               f"{sum(optimal)}/{len(optimal)} seeds optimal"),
    ]


def ppo_figures() -> list[Figure]:
    figures = []
    for env_id in ("CartPole-v1", "Acrobot-v1"):
        f = f"ppo_{env_id}.json:"
        g, t = f + "greedy_eval.", f + "timing."
        for column, field in (("mean", "mean"), ("min", "min"), ("max", "max")):
            figures.append(Figure(Cell(PPO, (env_id,), column), (g + field,), "{:.1f}"))
        figures += [
            Figure(Cell(PPO, (env_id,), "IQM [95% CI]"),
                   (g + "iqm", g + "iqm_ci95.0", g + "iqm_ci95.1"), mean_ci),
            Figure(Cell(PPO, (env_id,), "rljax steps/s 1 seed / 8 seeds"),
                   (t + "rljax_1_seed.env_steps_per_s", t + "rljax_8_seeds.env_steps_per_s"),
                   lambda a, b: f"{rate(a)} / {rate(b)}"),
            Figure(Cell(PPO, (env_id,), "PureJaxRL 1 / 8"),
                   (t + "purejaxrl_1_seed.env_steps_per_s", t + "purejaxrl_8_seeds.env_steps_per_s"),
                   lambda a, b: f"{rate(a)} / {rate(b)}"),
            Figure(Cell(PPO, (env_id,), "compile (1 / 8 seeds)"),
                   (t + "rljax_1_seed.compile_s", t + "rljax_8_seeds.compile_s"),
                   "{:.1f} s / {:.1f} s"),
        ]
    ratio = "timing.speed_ratio_rljax_over_purejaxrl_"
    figures.append(Figure(None, tuple(f"ppo_{e}.json:{ratio}{n}" for e in ("CartPole-v1", "Acrobot-v1")
                                      for n in ("1_seed", "8_seeds")),
                          "rljax is {:.2f}x / {:.2f}x PureJaxRL's speed on CartPole and "
                          "{:.2f}x / {:.2f}x on Acrobot (1 / 8 seeds)"))
    figures.append(Figure(None, ("ppo_CartPole-v1.json:machine.load_average_1_5_15min.0",
                                 "ppo_CartPole-v1.json:machine.load_average_at_end.0",
                                 "ppo_Acrobot-v1.json:machine.load_average_1_5_15min.0",
                                 "ppo_Acrobot-v1.json:machine.load_average_at_end.0"),
                          "1-minute load average {:.1f} at the start and {:.1f} at the end on "
                          "CartPole, {:.1f} and {:.1f} on Acrobot"))
    return figures


def reinforce_figures() -> list[Figure]:
    figures = []
    for env_id in ("CartPole-v1", "Acrobot-v1"):
        for variant, baseline in (("REINFORCE + baseline", "value"), ("REINFORCE", "none")):
            r = f"reinforce_{env_id}.json:runs.{baseline}."
            for column in ("mean", "min", "max"):
                figures.append(Figure(Cell(REINFORCE, (env_id, variant), column), (r + column,),
                                      "{:.1f}"))
            figures.append(Figure(Cell(REINFORCE, (env_id, variant), "IQM [95% CI]"),
                                  (r + "iqm", r + "iqm_ci95.0", r + "iqm_ci95.1"), mean_ci))
            figures.append(Figure(Cell(REINFORCE, (env_id, variant), "real env steps/s (8 seeds)"),
                                  (r + "real_env_steps_per_s",), rate))
    figures.append(Figure(
        None, tuple(f"reinforce_{e}.json:runs.{b}.real_env_steps_per_seed"
                    for e in ("CartPole-v1", "Acrobot-v1") for b in ("value", "none")),
        lambda cv, cn, av, an: "The 1M slots held a mean of "
        f"{rate(sum(cv) / len(cv))} (with the baseline) and {rate(sum(cn) / len(cn))} (plain) real "
        f"steps per seed on CartPole, {rate(sum(av) / len(av))} and {rate(sum(an) / len(an))} on "
        "Acrobot"))
    return figures


EXPERIMENT_LABELS = {"reinforce": "REINFORCE", "reinforce_baseline": "REINFORCE + baseline",
                     "ppo": "PPO"}


def experiment_figures() -> list[Figure]:
    summary = json.loads((RESULTS / "seed_experiment.json").read_text())["summary"]
    figures = []
    for env_id, cells in summary.items():
        for index, cell in enumerate(cells):
            c = f"seed_experiment.json:summary.{env_id}.{index}."
            row = (env_id, EXPERIMENT_LABELS[cell["algorithm"]], f"{cell['learning_rate']:g}")
            figures += [
                Figure(Cell(EXPERIMENT, row, "reached"),
                       (c + "seeds_reached", "seed_experiment.json:num_seeds"), of_seeds),
                Figure(Cell(EXPERIMENT, row, "median episodes to threshold"),
                       (c + "median_episodes_to_threshold",), median),
                Figure(Cell(EXPERIMENT, row, "median env steps to threshold"),
                       (c + "median_steps_to_threshold",), median),
                Figure(Cell(EXPERIMENT, row, "final return (prev. 20, mean over seeds)"),
                       (c + "mean_final_return",), "{:.1f}"),
                Figure(Cell(EXPERIMENT, row, "diverged"),
                       (c + "num_diverged", "seed_experiment.json:num_seeds"), of_seeds),
            ]
    claims = json.loads((RESULTS / "seed_experiment.json").read_text())["claims"]
    for index, claim in enumerate(claims):
        c = f"seed_experiment.json:claims.{index}."
        if claim.get("measured_ratio") is not None:
            figures.append(Figure(None, (c + "claim", c + "measured_ratio", c + "claimed_ratio",
                                         c + "verdict"),
                                  "- {}: measured ratio {:.3f} (claimed {:.3f}); **{}**"))
        else:
            figures.append(Figure(None, (c + "claim", c + "verdict"), "- {}: **{}**"))
    b = "seed_experiment.json:budgets."
    figures.append(Figure(None, (b + "CartPole-v1/reinforce", b + "Acrobot-v1/reinforce",
                                 b + "CartPole-v1/ppo"),
                          lambda c, a, p: f"REINFORCE {c // 1000}k / {a // 1000}k step slots on "
                                          f"CartPole / Acrobot, PPO {p // 1000}k steps"))
    figures.append(Figure(None, ("seed_experiment.json:grid_s", "seed_experiment.json:compile_s",
                                 "seed_experiment.json:run_s"),
                          "took {:.0f} s on the 2-core Xeon ({:.0f} s compiling, {:.0f} s running"))
    return figures


def dqn_figures() -> list[Figure]:
    figures = []
    for env_id in ("CartPole-v1", "Acrobot-v1"):
        s = f"dqn_{env_id}.json:rljax.eval_returns_per_seed_mean."
        for column in ("mean", "min", "max"):
            figures.append(Figure(Cell(DQN, (env_id,), column), (s + column,), "{:.1f}"))
        figures.append(Figure(Cell(DQN, (env_id,), "IQM [95% CI]"),
                              (s + "iqm", s + "iqm_ci95.0", s + "iqm_ci95.1"), mean_ci))
        figures.append(Figure(Cell(DQN, (env_id,), "PureJaxRL mean"),
                              (f"dqn_{env_id}.json:purejaxrl.eval_returns_per_seed_mean.mean",),
                              "{:.1f}"))
    for name, label in (("rljax", "rljax"), ("purejaxrl", "PureJaxRL")):
        p = f"dqn_speed_CartPole-v1.json:programs.{name}_"
        figures.append(Figure(Cell(DQN_SPEED, (label,), "1 seed"),
                              (p + "1_seed.env_steps_per_s",), lambda v: f"{v / 1e3:.1f}k"))
        figures.append(Figure(Cell(DQN_SPEED, (label,), "8 seeds (one program)"),
                              (p + "8_seeds.env_steps_per_s",), lambda v: f"{v / 1e3:.1f}k"))
    m = "dqn_CartPole-v1.json:rljax."
    figures.append(Figure(None, (m + "compiled_memory_8_seeds.output_size_mib",
                                 m + "compiled_memory_8_seeds.temp_size_mib",
                                 m + "peak_rss_mib_after_8_seed_run"),
                          lambda out, temp, rss: f"{out:.0f} MiB of output buffers (8 replay "
                          f"buffers and networks) and {temp:.1f} MiB of XLA scratch in the "
                          f"compiled program; {rss / 1024:.1f} GiB resident"))
    return figures


def q_learning_figures() -> list[Figure]:
    figures = []
    for name in ("4x4", "8x8"):
        r = f"q_learning.json:results.{name}."
        figures += [
            Figure(Cell(Q_LEARNING, (name,), "env steps per seed"), (r + "env_steps_per_seed",),
                   lambda n: f"{n // 10**6}M" if n % 10**6 == 0 else f"{n // 1000}k"),
            Figure(Cell(Q_LEARNING, (name,), "learned greedy P(goal)"),
                   (r + "learned_success_exact",), mean_std),
            Figure(Cell(Q_LEARNING, (name,), "empirical (1000 episodes)"),
                   (r + "learned_success_empirical",), mean_std),
            Figure(Cell(Q_LEARNING, (name,), "Q*-greedy P(goal)"),
                   (r + "optimal_policy_success_exact",), "{:.3f}"),
            Figure(Cell(Q_LEARNING, (name,), "best possible within the limit"),
                   (r + "finite_horizon_optimum",), "{:.3f}"),
        ]
    figures.append(Figure(Cell(Q_LEARNING, ("4x4",), "seeds optimal in every state"),
                          ("q_learning.json:results.4x4.learned_policy_optimal",),
                          lambda optimal: f"{sum(optimal)}/{len(optimal)}"))
    figures.append(Figure(Cell(Q_LEARNING, ("8x8",), "seeds optimal in every state"),
                          ("q_learning.json:results.8x8.learned_policy_optimal",
                           "q_learning.json:results.8x8.learned_optimal_action_fraction"),
                          lambda optimal, fraction: f"{sum(optimal)}/{len(optimal)} "
                          f"({min(fraction) * 100:.0f}-{max(fraction):.0%} of states)"))
    return figures


def sweep_figures() -> list[Figure]:
    figures = []
    for algo, label in (("ppo", "PPO"), ("dqn", "DQN")):
        for seeds in (8, 32):
            def at(devices, field):
                return f"sweep_scaling.json:scaling[algo={algo},seeds={seeds},devices={devices}]" \
                       f".{field}"
            row = (label, str(seeds))
            figures += [
                Figure(Cell(SWEEP, row, "1 device"), (at(1, "env_steps_per_s"),), rate),
                Figure(Cell(SWEEP, row, "2 devices"), (at(2, "env_steps_per_s"),), rate),
                Figure(Cell(SWEEP, row, "speed-up"), (at(2, "speedup_vs_1_device"),), "{:.2f}x"),
            ]
    m = "sweep_scaling.json:memory"
    figures.append(Figure(None, tuple(f"{m}[algo={a}].{f}" for a in ("ppo", "dqn")
                                      for f in ("temp_bytes", "output_bytes")),
                          lambda pt, po, dt, do: f"PPO {pt / 2**20:.1f} MiB scratch + "
                          f"{po / 2**20:.1f} MiB outputs; DQN {dt / 2**20:.1f} MiB scratch + "
                          f"{do / 2**20:.1f} MiB outputs"))
    return figures


FIGURES: list[Figure] = [
    *parity_figures(), *throughput_figures(), *algorithm_figures(), *ppo_figures(),
    *reinforce_figures(), *experiment_figures(), *dqn_figures(), *q_learning_figures(),
    *sweep_figures(),
]


def _figure_id(figure: Figure) -> str:
    where = figure.where
    place = "phrase" if where is None else f"{where.table.split('|')[1].strip()}|" \
            f"{'|'.join(where.row)}|{where.column}"
    return f"{place}<-{figure.keys[0].split(':')[0]}"


@pytest.mark.parametrize("figure", FIGURES, ids=[_figure_id(f) for f in FIGURES])
def test_readme_figure_equals_its_results_file(figure):
    expected = figure.text()
    if figure.where is None:  # a phrase, compared with line breaks as spaces
        assert " ".join(expected.split()) in " ".join(README.read_text().split()), \
            f"README does not say {expected!r}"
    else:
        assert readme_cell(figure.where) == expected


def test_readme_never_calls_a_machine_quiet():
    # results record load averages; README describes the load from them instead
    assert "quiet" not in README.read_text().lower()


def test_a_changed_result_no_longer_matches_the_readme(monkeypatch, tmp_path):
    # the comparison above must be able to fail: shift one recorded figure and look again
    shifted = tmp_path / "results"
    shifted.mkdir()
    data = json.loads((RESULTS / "ppo_CartPole-v1.json").read_text())
    data["timing"]["rljax_8_seeds"]["compile_s"] += 1.0
    (shifted / "ppo_CartPole-v1.json").write_text(json.dumps(data))
    monkeypatch.setattr(sys.modules[__name__], "RESULTS", shifted)
    figure = Figure(Cell(PPO, ("CartPole-v1",), "compile (1 / 8 seeds)"),
                    ("ppo_CartPole-v1.json:timing.rljax_1_seed.compile_s",
                     "ppo_CartPole-v1.json:timing.rljax_8_seeds.compile_s"), "{:.1f} s / {:.1f} s")
    assert readme_cell(figure.where) != figure.text()


# ---------------------------------------------------------------------------------------------
# The provenance block
# ---------------------------------------------------------------------------------------------


def git(folder: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=folder, check=True, capture_output=True,
                          text=True).stdout.strip()


@pytest.fixture
def peer_checkout(tmp_path):
    """A git checkout of a stand-in peer whose origin is a local folder (as a mirror clone is)."""
    origin = tmp_path / "mirror-origin"
    origin.mkdir()
    git(origin, "init", "-q", "-b", "main")
    (origin / "ppo.py").write_text("# a peer\n")
    git(origin, "add", "ppo.py")
    git(origin, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "peer")
    checkout = tmp_path / "peers" / "purejaxrl"
    subprocess.run(["git", "clone", "-q", str(origin), str(checkout)], check=True)
    return checkout


def test_provenance_block_has_every_field_and_no_peer_path(peer_checkout):
    argv = ["benchmarks/ppo.py", "--env", "CartPole-v1", "--purejaxrl", str(peer_checkout)]
    block = machine.finish(machine.provenance(
        peers={"purejaxrl": (str(peer_checkout), "github.com/luchris429/purejaxrl")}, argv=argv))

    assert set(block) == set(machine.PROVENANCE_FIELDS)
    assert block["command"] == ("python benchmarks/ppo.py --env CartPole-v1 --purejaxrl "
                                "'<purejaxrl checkout>'")
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\+00:00", block["date"])
    assert block["python"] == ".".join(map(str, sys.version_info[:3]))
    versions = block["versions"]
    assert set(versions) == {"rljax", "jax", "jaxlib", "flax", "optax", "chex", "gymnax",
                             "gymnasium", "numpy"}
    import importlib.metadata

    import jax
    import numpy

    assert versions["rljax"] == rljax.__version__
    assert versions["jax"] == jax.__version__ and versions["numpy"] == numpy.__version__
    assert versions["gymnasium"] == importlib.metadata.version("gymnasium")
    assert block["cpu"] and block["cores"] >= 1
    for key in ("load_average_before", "load_average_after"):
        assert len(block[key]) == 3 and all(v >= 0 for v in block[key])

    source = block["rljax"]
    if (ROOT / ".git").exists():
        assert source["commit"] == git(ROOT, "rev-parse", "HEAD")
        assert source["dirty"] == bool(git(ROOT, "status", "--porcelain"))
        assert source["reason"] is None
    else:
        assert source["commit"] is None and source["reason"]

    assert block["peers"] == {"purejaxrl": {
        "repository": "github.com/luchris429/purejaxrl",
        "commit": git(peer_checkout, "rev-parse", "HEAD"), "dirty": False, "reason": None}}
    text = json.dumps(block)
    assert str(peer_checkout) not in text and str(peer_checkout.parent.parent) not in text


@pytest.mark.parametrize("argv, command", [
    ([str(ROOT / "benchmarks" / "dqn.py"), "--env", "Acrobot-v1"],
     "python benchmarks/dqn.py --env Acrobot-v1"),
    (["/opt/venv/bin/rljax", "reproduce", "--quick"], "rljax reproduce --quick"),
    (["/opt/venv/lib/site-packages/somepkg/__main__.py", "--x"], "python -m somepkg --x"),
    (["/somewhere/else/run.py", "--purejaxrl=/p/purejaxrl", "a b"],
     "python run.py '--purejaxrl=<purejaxrl checkout>' 'a b'"),
])
def test_command_line_is_recorded_as_run_without_local_paths(argv, command):
    block = machine.provenance(peers={"purejaxrl": ("/p/purejaxrl", "github.com/o/p")}, argv=argv)
    assert block["command"] == command


def test_peer_source_reads_a_bare_mirror_a_fork_and_a_dirty_tree(peer_checkout, tmp_path):
    commit = git(peer_checkout, "rev-parse", "HEAD")
    bare = tmp_path / "bare"
    subprocess.run(["git", "clone", "-q", "--bare", str(peer_checkout), str(bare)], check=True)
    assert machine.peer_source(bare, "github.com/o/p") == {
        "repository": "github.com/o/p", "commit": commit, "dirty": None, "reason": None}

    git(peer_checkout, "remote", "set-url", "origin", "git@github.com:someone/purejaxrl.git")
    (peer_checkout / "ppo.py").write_text("# changed\n")
    source = machine.peer_source(peer_checkout / ".", "github.com/luchris429/purejaxrl")
    assert source["repository"] == "github.com/someone/purejaxrl"
    assert source["dirty"] is True

    plain = tmp_path / "plain"
    plain.mkdir()
    source = machine.peer_source(plain, "github.com/o/p")
    assert source["commit"] is None and "not a git checkout" in source["reason"]
    broken = tmp_path / "broken"  # git's error names the folder: the record must not
    broken.mkdir()
    (broken / ".git").write_text("not a gitfile\n")
    source = machine.peer_source(broken, "github.com/o/p")
    assert source["commit"] is None and source["reason"]
    assert str(tmp_path) not in json.dumps(source)


def test_rljax_source_names_no_commit_outside_its_own_checkout(monkeypatch, tmp_path,
                                                               peer_checkout):
    # not a git folder at all, and a folder deep inside some other repository (an installed copy)
    for folder in (tmp_path / "site-packages" / "rljax", peer_checkout / "lib" / "rljax"):
        folder.mkdir(parents=True)
        monkeypatch.setattr(machine, "_PACKAGE_DIR", folder)
        source = machine.rljax_source()
        assert source["version"] == rljax.__version__
        assert source["commit"] is None and source["dirty"] is None and source["reason"]


def test_every_benchmark_that_writes_results_records_provenance():
    for script in sorted((ROOT / "benchmarks").glob("*.py")):
        source = script.read_text()
        if script.name.startswith("_") or "results" not in source:
            continue
        if re.search(r"json\.dump|write_json|write_text\(json", source):
            assert "provenance" in source, f"{script.name} writes results without provenance"


# Results written before the provenance block existed; empty this once results/ is regenerated.
PREDATES_PROVENANCE = {
    "dqn_Acrobot-v1.json", "dqn_CartPole-v1.json", "env_parity.json", "env_throughput.json",
    "env_throughput_run1.json", "env_throughput_run2.json", "ppo_Acrobot-v1.json",
    "ppo_CartPole-v1.json", "q_learning.json", "reinforce_Acrobot-v1.json",
    "reinforce_CartPole-v1.json", "seed_experiment.json", "sweep_scaling.json",
}


@pytest.mark.parametrize("name", sorted(p.name for p in RESULTS.glob("*.json")))
def test_results_file_carries_provenance(name):
    if name in PREDATES_PROVENANCE:
        pytest.xfail("written before the provenance block; regenerate, then drop it from the set")
    data = json.loads((RESULTS / name).read_text())
    block = data["provenance"]
    assert set(block) == set(machine.PROVENANCE_FIELDS)
    assert block["rljax"]["commit"] or block["rljax"]["reason"]
    assert block["load_average_after"] is not None
    for peer in block["peers"].values():
        assert re.fullmatch(r"[a-z0-9.-]+\.[a-z]+/[\w.-]+/[\w.-]+", peer["repository"])
        assert peer["commit"] or peer["reason"]
    peers = set(block["peers"]) | {"purejaxrl", "stable-baselines3", "cleanrl"}

    def strings(value):
        if isinstance(value, dict):
            for item in value.values():
                yield from strings(item)
        elif isinstance(value, list):
            for item in value:
                yield from strings(item)
        elif isinstance(value, str):
            yield value

    local = [s for s in strings(data) if re.search(r"(^|[\s'=])/\S*(" + "|".join(peers) + ")", s)]
    assert not local, f"local peer paths recorded: {local}"
