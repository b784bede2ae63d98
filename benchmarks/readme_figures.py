"""README.md's figures, each tied to the results/*.json values it shows: check them or rewrite them.

    python -m benchmarks.readme_figures --check   # exit 1 listing every figure README gets wrong
    python -m benchmarks.readme_figures --write   # rewrite every figure in README.md from results/

A figure sits in README either in a table cell (`Cell`: the table whose header line starts with
`table`, the row whose first cells are `row`, the column headed `column`) or in running text
(`Phrase`: a `str.format` template whose fixed words find the sentence and whose `{}` fields hold
the numbers). Its `keys` name JSON values as "file.json:path.to.value" (`list[key=value,...]`
picks the one row of a list that matches, a value in double quotes where it holds a comma; a
number picks by index). `--write` refuses, writing nothing, when any figure's place cannot be
found exactly once, or when the results no longer bear out a sentence around a figure (`holds`),
so it never corrupts README; it leaves alone the figures whose results file does not exist yet.
Needs only the standard library.

To re-point a figure after a benchmark's output changes, edit its entry in `figures()`.
"""

from __future__ import annotations

import argparse
import functools
import json
import re
import string
import sys
from pathlib import Path
from typing import Any, Callable, NamedTuple, Sequence

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
RESULTS = ROOT / "results"


class MissingResult(LookupError):
    """The results file a figure comes from does not exist (yet)."""


class LocationError(ValueError):
    """A figure's place in README cannot be found exactly once."""


# ---------------------------------------------------------------------------------------------
# Where a figure sits, and what it shows
# ---------------------------------------------------------------------------------------------


class Cell(NamedTuple):
    """A README table cell: the table whose header line starts with `table`, the row whose
    first cells are `row`, the column headed `column`."""

    table: str
    row: tuple[str, ...]
    column: str


class Phrase(NamedTuple):
    """Running text: `template` is README's words with a `{}` (format spec allowed) per figure.

    Every field needs fixed text on both sides (that is how the writer finds where it ends), and
    a field's value never spans a line break."""

    template: str


class Figure(NamedTuple):
    """README shows, at `where`, the values of `keys` formatted by `format`.

    For a Cell, `format` is a `str.format` string or a function of the values returning the cell's
    text. For a Phrase, `format` is None (the values fill the template's fields in order) or a
    function of the values returning the list of the template's field values."""

    where: Cell | Phrase
    keys: tuple[str, ...]
    format: str | Callable[..., Any] | None = None

    def values(self, results: Path = RESULTS) -> list[Any]:
        return [value_at(key, results) for key in self.keys]

    def fields(self, results: Path = RESULTS) -> list[str]:
        """The text of each of a Phrase's fields, in order."""
        assert isinstance(self.where, Phrase)
        values = self.values(results)
        args = values if self.format is None else list(self.format(*values))
        specs = [spec for _, name, spec, _ in string.Formatter().parse(self.where.template)
                 if name is not None]
        if len(specs) != len(args):
            raise ValueError(f"{len(args)} values for the {len(specs)} fields of "
                             f"{self.where.template!r}")
        return [format(arg, spec) for arg, spec in zip(args, specs)]

    def text(self, results: Path = RESULTS) -> str:
        """What README must show: the cell's text, or the whole phrase."""
        if isinstance(self.where, Phrase):
            fields = iter(self.fields(results))
            return "".join(literal + (next(fields) if name is not None else "")
                           for literal, name, _, _ in string.Formatter().parse(self.where.template))
        values = self.values(results)
        if callable(self.format):
            return self.format(*values)
        return self.format.format(*values)

    def label(self) -> str:
        """A short name: where the figure sits and the file it comes from."""
        if isinstance(self.where, Phrase):
            place = "phrase:" + " ".join(self.where.template.split()[:6])
        else:
            place = (f"{self.where.table.split('|')[1].strip()}|{'|'.join(self.where.row)}|"
                     f"{self.where.column}")
        return f"{place}<-{self.keys[0].split(':')[0]}"


# ---------------------------------------------------------------------------------------------
# Reading the results files
# ---------------------------------------------------------------------------------------------


def _segments(path: str) -> list[str]:
    """Split "a.b[k=0.01].c" on the dots outside brackets."""
    parts, depth, quoted, current = [], 0, False, ""
    for char in path:
        quoted ^= char == '"'
        if not quoted:
            depth += {"[": 1, "]": -1}.get(char, 0)
        if char == "." and depth == 0 and not quoted:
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


def load(name: str, results: Path = RESULTS) -> Any:
    """The parsed results file `name` under `results` (read-only: callers share it);
    MissingResult when it does not exist."""
    file = Path(results) / name
    if not file.is_file():
        raise MissingResult(f"results/{name} does not exist yet (run its benchmark)")
    stat = file.stat()
    return _parsed(str(file), stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=256)
def _parsed(file: str, mtime_ns: int, size: int) -> Any:
    """One parse per version of a file (README's ~550 figures read ~40 files ~800 times)."""
    return json.loads(Path(file).read_text())


def value_at(key: str, results: Path = RESULTS) -> Any:
    """The value at "file.json:path" (see the module docstring); KeyError naming the key when
    the path is not in the file."""
    name, _, path = key.partition(":")
    value = load(name, results)
    for segment in _segments(path):
        match = re.fullmatch(r"([^\[]*)\[(.*)\]", segment)
        try:
            if match:
                value = value[match.group(1)] if match.group(1) else value
                wanted = dict(re.findall(r'(\w+)=("(?:[^"\\]|\\.)*"|[^,]*)', match.group(2)))
                rows = [r for r in value
                        if all(r.get(k) == _literal(v) for k, v in wanted.items())]
                if len(rows) != 1:
                    raise KeyError(f"{len(rows)} rows match [{match.group(2)}] in {key}")
                value = rows[0]
            elif isinstance(value, list):
                value = value[int(segment)]
            else:
                value = value[segment]
        except (KeyError, IndexError, TypeError, ValueError) as error:
            raise KeyError(f"{key}: no {segment!r} ({error})") from None
    return value


# ---------------------------------------------------------------------------------------------
# Reading and rewriting README
# ---------------------------------------------------------------------------------------------


def split_cells(line: str) -> list[str]:
    return [cell.strip() for cell in line.strip().strip("|").split("|")]


@functools.lru_cache(maxsize=8)
def tables(text: str) -> tuple[tuple[str, list[str], list[tuple[int, list[str]]]], ...]:
    """(header line, header cells, [(line number, cells) per row]) of every markdown table
    (read-only: cached per text, as every cell of one README looks its table up again)."""
    found, lines = [], text.splitlines()
    i = 0
    while i < len(lines):
        if lines[i].startswith("|") and i + 1 < len(lines) and lines[i + 1].startswith("|---"):
            header, rows, i = lines[i], [], i + 2
            while i < len(lines) and lines[i].startswith("|"):
                rows.append((i, split_cells(lines[i])))
                i += 1
            found.append((header, split_cells(header), rows))
        else:
            i += 1
    return tuple(found)


def locate_cell(text: str, cell: Cell) -> tuple[int, int]:
    """(line number, column index) of a cell; LocationError unless table, row and column are
    each found exactly once."""
    matching = [t for t in tables(text) if t[0].startswith(cell.table)]
    if len(matching) != 1:
        raise LocationError(f"{len(matching)} README tables start with {cell.table!r}")
    _, header, rows = matching[0]
    if header.count(cell.column) != 1:
        raise LocationError(f"column {cell.column!r} is not once in {header}")
    lines = [number for number, cells in rows if tuple(cells[: len(cell.row)]) == cell.row]
    if len(lines) != 1:
        raise LocationError(f"{len(lines)} rows {cell.row} in the table {cell.table!r}")
    return lines[0], header.index(cell.column)


def read_cell(text: str, cell: Cell) -> str:
    """The text of one table cell."""
    line, column = locate_cell(text, cell)
    return split_cells(text.splitlines()[line])[column]


def _phrase_pattern(template: str) -> re.Pattern:
    """A regex for the template: its fixed words literally (any run of whitespace matching any
    other), each field as one group that does not cross a line."""
    parts, previous_field = [], False
    parsed = list(string.Formatter().parse(template))
    for index, (literal, name, _, _) in enumerate(parsed):
        if previous_field and not literal:
            raise ValueError(f"two fields with no text between them in {template!r}")
        parts.append("".join(r"\s+" if word.isspace() else re.escape(word)
                             for word in re.split(r"(\s+)", literal) if word))
        if name is not None:
            if index == 0 and not literal:
                raise ValueError(f"{template!r} starts with a field: give it fixed text first")
            parts.append(r"([^\n]+?)")
        previous_field = name is not None
    if previous_field:
        raise ValueError(f"{template!r} ends with a field: give it fixed text after")
    return re.compile("".join(parts))


def locate_phrase(text: str, phrase: Phrase) -> re.Match:
    """The one place the phrase's fixed words occur; LocationError when none or several."""
    matches = list(_phrase_pattern(phrase.template).finditer(text))
    if len(matches) != 1:
        raise LocationError(f"{len(matches)} places in README read {phrase.template!r}")
    return matches[0]


def _normalised(text: str) -> str:
    return " ".join(text.split())


def shows(text: str, figure: Figure, results: Path = RESULTS) -> bool:
    """Whether README text shows the figure as its results file says (phrases compared with line
    breaks as spaces)."""
    if isinstance(figure.where, Phrase):
        return _normalised(figure.text(results)) in _normalised(text)
    return read_cell(text, figure.where) == figure.text(results)


def set_figure(text: str, figure: Figure, results: Path = RESULTS) -> str:
    """README text with this one figure rewritten from its results file."""
    if isinstance(figure.where, Phrase):
        match = locate_phrase(text, figure.where)
        for group, field in reversed(list(enumerate(figure.fields(results), start=1))):
            text = text[: match.start(group)] + field + text[match.end(group):]
        return text
    number, column = locate_cell(text, figure.where)
    lines = text.split("\n")
    cells = split_cells(lines[number])
    new = figure.text(results)
    if cells[column] != new:
        if "|" in new or "\n" in new:
            raise LocationError(f"{figure.label()}: {new!r} cannot sit in a table cell")
        cells[column] = new
        lines[number] = "| " + " | ".join(cells) + " |"
    return "\n".join(lines)


class Report(NamedTuple):
    """What comparing README with the results found."""

    wrong: list[str]  # figures README shows differently, with both texts
    missing: list[str]  # figures whose results file does not exist
    broken: list[str]  # figures whose place or JSON value cannot be found


def check(text: str, figure_list: Sequence[Figure], results: Path = RESULTS) -> Report:
    """Compare every figure in README text with its results file."""
    report = Report([], [], [])
    for figure in figure_list:
        try:
            if not shows(text, figure, results):
                shown = "" if isinstance(figure.where, Phrase) else \
                    f" shows {read_cell(text, figure.where)!r},"
                report.wrong.append(f"{figure.label()}:{shown} results say "
                                    f"{figure.text(results)!r}")
        except MissingResult as error:
            report.missing.append(f"{figure.label()}: {error}")
        except (LocationError, KeyError, ValueError) as error:
            report.broken.append(f"{figure.label()}: {error}")
    return report


def rewrite(text: str, figure_list: Sequence[Figure], results: Path = RESULTS) -> tuple[str, Report]:
    """README text with every figure rewritten from its results file, and the check of it
    (whose `missing` lists the figures left alone for want of their results file).

    Raises LocationError, changing nothing, when any figure's place or value cannot be found,
    or when the rewritten text would still not show every figure."""
    new, broken = text, []
    for figure in figure_list:
        try:
            new = set_figure(new, figure, results)
        except MissingResult:
            continue
        except (LocationError, KeyError, ValueError) as error:
            broken.append(f"{figure.label()}: {error}")
    if broken:
        raise LocationError("README not written; these figures cannot be placed:\n  "
                            + "\n  ".join(broken))
    after = check(new, figure_list, results)
    if after.wrong or after.broken:
        raise LocationError("README not written; after rewriting, these figures still differ "
                            "(overlapping places?):\n  " + "\n  ".join(after.wrong + after.broken))
    return new, after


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


def steps(value: int) -> str:
    """A step budget: 500k, 1M, 3M."""
    return f"{value // 10**6}M" if value % 10**6 == 0 else f"{value // 1000}k"


def sci(value: float) -> str:
    """A rate in README's short scientific form: 3e-3, 2.5e-4."""
    mantissa, exponent = f"{value:e}".split("e")
    return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"


def mean_ci(mean: float, low: float, high: float) -> str:
    return f"{mean:.1f} [{low:.1f}, {high:.1f}]"


def of_seeds(count: int, seeds: int) -> str:
    return f"{count}/{seeds}"


def median(value: float | None) -> str:
    return "-" if value is None else f"{value:,.0f}"


def mean(values: Sequence[float]) -> float:
    return sum(values) / len(values)


def mean_std(values: list[float]) -> str:
    centre = mean(values)
    std = (sum((v - centre) ** 2 for v in values) / len(values)) ** 0.5  # numpy's default ddof 0
    return f"{centre:.3f} ± {std:.3f}"


def count_at_least(values: list[float], threshold: float = 500.0) -> int:
    return sum(v >= threshold for v in values)


def holds(condition: bool, words: str, claim: str) -> str:
    """`words` where the results still bear README's prose out; ValueError (so --write refuses
    and --check lists it) when they no longer do and the sentence needs rewriting by hand."""
    if not condition:
        raise ValueError(f"the results no longer show that {claim}: rewrite the sentence")
    return words


def load_keys(name: str, results: Path = RESULTS) -> tuple[str, str]:
    """Keys of the 1-minute load average before and after the work in results file `name`:
    its provenance block, or the `machine` block of a file written before provenance existed.
    (Once every file carries provenance the second branch can go.)"""
    try:
        data = load(name, results)
    except MissingResult:
        data = {"provenance": None}
    if "provenance" in data:
        return (f"{name}:provenance.load_average_before.0",
                f"{name}:provenance.load_average_after.0")
    return f"{name}:machine.load_average_1_5_15min.0", f"{name}:machine.load_average_at_end.0"


def _has_provenance(name: str, results: Path) -> bool:
    try:
        return "provenance" in load(name, results)
    except MissingResult:
        return True


# ---------------------------------------------------------------------------------------------
# The figures README quotes
# ---------------------------------------------------------------------------------------------

PARITY = "| precision | env | policy | transitions | terminated | truncated | max abs obs error"
PARITY_BOX = "| precision | env | policy | transitions | terminated | truncated | max relative obs"
THROUGHPUT = "| env | N | rljax | rljax step_batch | rljax.rollout | gymnax |"
ALGORITHMS = "| algorithm | module | measured"
PPO = "| env | mean | min | max | IQM [95% CI] | rljax steps/s"
REINFORCE = "| env | variant | mean |"
EXPERIMENT = "| env | algorithm | lr |"
DQN = "| env | mean | min | max | IQM [95% CI] | PureJaxRL mean |"
DQN_SPEED = "| CartPole-v1 env steps/s |"
SPEED = "| algorithm | env | rljax 1 seed |"
Q_LEARNING = "| map (slippery) |"
SWEEP = "| algorithm | seeds | 1 device |"
ROBUSTNESS = "| algorithm | env (32 seeds) | mean |"
PRESETS = "| preset | env | budget |"
TIME_TO_SOLVE = "| CartPole-v1, 8 seeds | env steps per seed |"

ROBUSTNESS_ROWS = {
    "ppo": "PPO", "reinforce": "REINFORCE", "reinforce_baseline": "REINFORCE + baseline",
    "dqn": "DQN",
}
PRESET_ROWS = {"ppo": "PPO", "dqn": "DQN", "reinforce": "REINFORCE + baseline"}

# The policies benchmarks/env_parity.py compares each env under (its rows' "policy").
PARITY_POLICIES = {"CartPole-v1": ("random", "balancing"), "Acrobot-v1": ("random", "swinging")}
PARITY_BOX_POLICIES = {"Pendulum-v1": ("random[-3, 3]", "pumping"),
                       "MountainCar-v0": ("random", "following"),
                       "MountainCarContinuous-v0": ("random[-1.5, 1.5]", "following")}


def parity_figures(results: Path) -> list[Figure]:
    figures = []
    for table, policies, columns in (
        (PARITY, PARITY_POLICIES, (("max abs obs error", "max_obs_abs_error"),
                                   ("max relative state error", "max_state_rel_error"))),
        (PARITY_BOX, PARITY_BOX_POLICIES, (("max relative obs error", "max_obs_rel_error"),
                                           ("max relative state error", "max_state_rel_error"),
                                           ("max relative reward error", "max_reward_rel_error"))),
    ):
        for precision in ("float32", "float64"):
            for env_id, names in policies.items():
                for policy in names:
                    row = (f"env_parity.json:rows[precision={precision},env_id={env_id},"
                           f"policy={json.dumps(policy)}]")
                    for column, field, fmt in (
                        ("transitions", "transitions", "{}"), ("terminated", "terminated", "{}"),
                        ("truncated", "truncated", "{}"),
                        *((column, field, "{:.2g}") for column, field in columns),
                    ):
                        figures.append(Figure(Cell(table, (precision, env_id, policy), column),
                                              (f"{row}.{field}",), fmt))
    figures.append(Figure(Phrase("both stepped with the same action, {:,} transitions per policy;"),
                          ("env_parity.json:rows.0.transitions",)))
    return figures


def throughput_figures(results: Path) -> list[Figure]:
    columns = {"rljax": "rljax", "rljax step_batch": "rljax-step-batch",
               "rljax.rollout": "rljax-rollout", "gymnax": "gymnax",
               "Gymnasium SyncVectorEnv": "gymnasium-sync",
               "Gymnasium CartPoleVectorEnv": "gymnasium-vector"}
    ratios = {"rljax / gymnax": ("rljax", "gymnax", lambda a, b: f"{a / b:.2f}x"),
              "rljax / Sync": ("rljax", "gymnasium-sync", lambda a, b: f"{a / b:.0f}x"),
              "rljax / VectorEnv": ("rljax", "gymnasium-vector", vector_ratio),
              "step_batch / VectorEnv": ("rljax-step-batch", "gymnasium-vector", vector_ratio),
              "rljax.rollout / VectorEnv": ("rljax-rollout", "gymnasium-vector", vector_ratio)}
    figures = []

    def at(env_id, impl, n):
        return (f"env_throughput.json:results[env_id={env_id},impl={impl},num_envs={n}]"
                ".steps_per_second")

    for env_id in ("CartPole-v1", "Acrobot-v1"):
        for n in (1, 64, 1024, 4096):
            row = (env_id, str(n))
            for column, impl in columns.items():
                if impl != "gymnasium-vector" or env_id == "CartPole-v1":  # no numpy Acrobot
                    figures.append(Figure(Cell(THROUGHPUT, row, column), (at(env_id, impl, n),), rate))
            for column, (ours, theirs, fmt) in ratios.items():
                if theirs != "gymnasium-vector" or env_id == "CartPole-v1":
                    figures.append(Figure(Cell(THROUGHPUT, row, column),
                                          (at(env_id, ours, n), at(env_id, theirs, n)), fmt))
    vector = tuple(at("CartPole-v1", impl, n) for n in (64, 4096)
                   for impl in ("rljax", "gymnasium-vector"))
    figures.append(Figure(
        Phrase("only for the envs that reset, is {} than it at"), vector,
        lambda r64, v64, r4k, v4k: [holds(v64 < r64 and v4k > r4k, "faster",
                                          "numpy's CartPoleVectorEnv beats vmapped "
                                          "env.step at 4096 envs, not at 64")]))
    crossover = "env_reset_crossover.json:rows[env_id={},num_envs={}]"
    figures.append(Figure(
        Phrase("CartPole, whose random episodes end every {:.0f} steps"),
        (crossover.format("CartPole-v1", 256) + ".episodes_per_env_step",),
        lambda rate_: [1 / rate_]))
    figures.append(Figure(
        Phrase("where-done over ahead: {} at 64 envs, {} at 256, {} at 512, {} at 4096); Acrobot"),
        tuple(crossover.format("CartPole-v1", n) + ".where_done_over_ahead"
              for n in (64, 256, 512, 4096)),
        lambda *r: [holds(r[0] < 1 and r[2] > 1 and r[3] > 1, f"{r[0]:.2f}x", "where-done loses "
                          "at 64 CartPole envs and wins from 512"), *(f"{x:.2f}x" for x in r[1:])]))
    figures.append(Figure(
        Phrase("would gain at every size ({} at 16 envs, {} at 4096), and keeps"),
        tuple(crossover.format("Acrobot-v1", n) + ".where_done_over_ahead" for n in (16, 4096)),
        lambda *r: [f"{x:.2f}x" for x in r]))
    figures.append(Figure(
        Phrase("So at 1024 and 4096 envs rljax.rollout is {} and {} numpy's vector env,"),
        tuple(at("CartPole-v1", impl, n) for impl in ("rljax-rollout", "gymnasium-vector")
              for n in (1024, 4096)),
        lambda r1k, r4k, v1k, v4k: [f"{r1k / v1k:.2f}x", f"{r4k / v4k:.2f}x"]))
    figures.append(Figure(
        Phrase("and `env.step_batch` {} and {} of it."),
        tuple(at("CartPole-v1", impl, n) for impl in ("rljax-step-batch", "gymnasium-vector")
              for n in (1024, 4096)),
        lambda b1k, b4k, v1k, v4k: [f"{b1k / v1k:.2f}x", f"{b4k / v4k:.2f}x"]))
    small = "env_step_batch_small.json:results[env_id={},impl={},num_envs={}].steps_per_second"
    figures.append(Figure(
        Phrase("(over vmapped `env.step`: CartPole {} at 1 env, {} at 4, Acrobot {} at 4,"),
        tuple(small.format(env_id, impl, n) for env_id, n in
              (("CartPole-v1", 1), ("CartPole-v1", 4), ("Acrobot-v1", 4))
              for impl in ("rljax-step-batch", "rljax")),
        lambda b1, v1, b4, v4, a4, av4: [f"{b1 / v1:.2f}x",
                                         holds(b4 > v4 and a4 > av4, f"{b4 / v4:.2f}x",
                                               "step_batch beats vmap(env.step) at 4 envs"),
                                         f"{a4 / av4:.2f}x"]))
    figures.append(Figure(Phrase("(`python -m benchmarks.env_throughput --steps-budget {}`: random"),
                          ("env_throughput.json:settings.steps_budget",)))
    figures.append(Figure(Phrase("timed once per round, in turn, median of {} rounds;"),
                          ("env_throughput.json:settings.repeats",)))
    figures.append(Figure(
        Phrase("rounds;\n{}-core {}, jax {}, 1-minute load average {:.1f} at the start, {:.1f} at the end;"),
        ("env_throughput.json:provenance.cores", "env_throughput.json:provenance.cpu",
         "env_throughput.json:provenance.versions.jax", *load_keys("env_throughput.json", results)),
        lambda cores, cpu, jax_version, *loads: [cores, cpu_label(cpu), jax_version, *loads]))
    return figures


def vector_ratio(a: float, b: float) -> str:
    """rljax over numpy's vector env as the table writes it: 0.95x, 2.1x, 41x, 191x."""
    return f"{a / b:.2g}x" if a / b < 100 else f"{a / b:.0f}x"


def algorithm_figures(results: Path) -> list[Figure]:
    measured = "measured (8 seeds, greedy evaluation, 100 episodes per seed)"
    return [
        Figure(Cell(ALGORITHMS, ("PPO (clip, KL penalty, none)",), measured),
               ("ppo_CartPole-v1.json:greedy_eval.mean",
                "ppo_CartPole-v1.json:greedy_eval.num_seeds_at_500",
                "ppo_CartPole-v1.json:greedy_eval.per_run",
                "ppo_Acrobot-v1.json:greedy_eval.mean",
                "ppo_CartPole-v1.json:config.total_timesteps"),
               lambda c, n, runs, a, t: f"CartPole-v1 {c:.1f} ({n}/{len(runs)} seeds 500), "
                                        f"Acrobot-v1 {a:.1f}, {t // 1000}k steps"),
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
               f"{mean(learned):.3f} (Q*'s policy: {star:.3f}), "
               f"{sum(optimal)}/{len(optimal)} seeds optimal"),
    ]


def ppo_figures(results: Path) -> list[Figure]:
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
    c = "ppo_CartPole-v1.json:"
    k = c + "config."
    figures.append(Figure(
        Phrase("CartPole defaults ({} envs x {} steps, {} epochs x {} minibatches, lr {} annealed to "
               "0, GAE({:g}, {:g}), clip {:g}, entropy {:g}, value clipping, grad-norm {:g})."),
        tuple(k + f for f in ("num_envs", "num_steps", "update_epochs", "num_minibatches",
                              "learning_rate", "anneal_lr", "clip_value_loss", "gamma",
                              "gae_lambda", "clip_eps", "ent_coef", "max_grad_norm")),
        lambda envs, n, epochs, minibatches, lr, anneal, clip_value, *rest: [
            envs, n, epochs, minibatches,
            holds(anneal and clip_value, sci(lr), "PPO anneals lr and clips the value loss"),
            *rest]))
    figures.append(Figure(
        Phrase("`python -m benchmarks.ppo --env <env> --purejaxrl <checkout>` ({} seeds x {} steps;"),
        (c + "timing.rljax_8_seeds.num_seeds", c + "config.total_timesteps"),
        lambda seeds, total: [seeds, steps(total)]))
    figures.append(Figure(
        Phrase("that is why {} 500 where PureJaxRL's"),
        (c + "greedy_eval.num_seeds_at_500", c + "greedy_eval.per_run"),
        lambda at_500, runs: ["every seed reaches" if at_500 == len(runs)
                              else f"{at_500} of {len(runs)} seeds reach"]))
    for objective in ("kl_penalty", "none"):
        g = f"ppo_CartPole-v1_{objective}.json:greedy_eval."
        figures.append(Figure(
            Phrase(objective + " {:.1f} (lowest seed {:.1f}, {}/{} seeds 500)"),
            (g + "mean", g + "min", g + "num_seeds_at_500", g + "per_run"),
            lambda mean, low, n, runs: [mean, low, n, len(runs)]))
    figures.append(Figure(
        Phrase("2-core Xeon, 1-minute load average {:.1f} at the start and {:.1f} at the end on "
               "CartPole, {:.1f} and {:.1f} on Acrobot;"),
        (*load_keys("ppo_CartPole-v1.json", results), *load_keys("ppo_Acrobot-v1.json", results))))
    return figures


def reinforce_figures(results: Path) -> list[Figure]:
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
    v = "reinforce_CartPole-v1.json:runs.value."
    figures.append(Figure(
        Phrase("Defaults: {} episodes per update, Adam lr {} for the policy and the baseline, "
               "gamma {:g},"),
        (v + "config.num_envs", v + "config.optimizer", v + "config.learning_rate",
         v + "config.value_learning_rate", v + "config.gamma"),
        lambda envs, optimizer, lr, value_lr, gamma: [
            envs, holds(optimizer == "adam" and lr == value_lr, sci(lr),
                        "the policy and the baseline share one Adam learning rate"), gamma]))
    # files written before provenance recorded no load: a phrase per regenerated file
    cartpole, acrobot = (f"reinforce_{e}.json" for e in ("CartPole-v1", "Acrobot-v1"))
    if _has_provenance(cartpole, results):
        figures.append(Figure(
            Phrase("greedy episodes per seed; 1-minute load average {:.1f} at the start and {:.1f} at "
                   "the end on CartPole"), load_keys(cartpole, results)))
    if _has_provenance(acrobot, results):
        figures.append(Figure(Phrase("at the end on CartPole, {:.1f} and {:.1f} on Acrobot; "
                                     "`results/reinforce_*.json`"),
                              load_keys(acrobot, results)))
    if _has_provenance(cartpole, results) or _has_provenance(acrobot, results):
        figures.append(Figure(
            Phrase("The steps/s column is wall-clock time (those load averages against {} "
                   "cores),"),
            (f"{cartpole}:provenance.cores",), lambda cores: [cores]))
    figures.append(Figure(
        Phrase("the baseline moves the final mean by {} on CartPole and by {} on Acrobot;"),
        tuple(f"reinforce_{e}.json:runs.{b}.mean" for e in ("CartPole-v1", "Acrobot-v1")
              for b in ("value", "none")),
        lambda cv, cn, av, an: [f"{cv - cn:+.1f}", f"{av - an:+.1f}"]))
    figures.append(Figure(
        Phrase("`python -m benchmarks.reinforce --env <env>` ({} seeds, {} step slots,"),
        (v + "num_seeds", v + "config.total_timesteps"),
        lambda seeds, total: [seeds, steps(total)]))
    figures.append(Figure(
        Phrase("The {} slots held a mean of {} (with the baseline) and {} (plain) real steps per "
               "seed on CartPole, {} and {} on Acrobot"),
        (v + "config.total_timesteps",
         *(f"reinforce_{e}.json:runs.{b}.real_env_steps_per_seed"
           for e in ("CartPole-v1", "Acrobot-v1") for b in ("value", "none"))),
        lambda total, *per_seed: [steps(total), *(rate(mean(values)) for values in per_seed)]))
    return figures


EXPERIMENT_LABELS = {"reinforce": "REINFORCE", "reinforce_baseline": "REINFORCE + baseline",
                     "ppo": "PPO"}


def _fixed(text: str) -> str:
    """Text from a results file used as a Phrase's fixed words."""
    return text.replace("{", "{{").replace("}", "}}")


def quick_verdict_figures(results: Path) -> list[Figure]:
    """The Quick start's sentence on how often the quick run decides the claims."""
    q = "quick_verdicts.json:"
    return [Figure(
        Phrase("with other seed keys, {} of {} groups of {} seeds decided all {} claims and {} of "
               "{} single verdicts were decided"),
        (q + "all_decided_groups", q + "groups", q + "seeds_per_group", q + "claims"),
        lambda all_decided, groups, seeds, claims: [
            all_decided, groups, seeds, len(claims), sum(c["decided_groups"] for c in claims),
            sum(c["groups"] for c in claims)])]


def experiment_figures(results: Path) -> list[Figure]:
    try:
        experiment = load("seed_experiment.json", results)
    except MissingResult:
        return []
    figures = []
    for env_id, cells in experiment["summary"].items():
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
    # a claim's text (fixed by rljax/experiment.py) finds its line; its numbers and verdict move
    for index, claim in enumerate(experiment["claims"]):
        c = f"seed_experiment.json:claims.{index}."
        if claim.get("measured_ratio") is not None:
            figures.append(Figure(
                Phrase(f"- {_fixed(claim['claim'])}: measured ratio {{:.3f}} (claimed {{:.3f}}); "
                       "**{}**"),
                (c + "measured_ratio", c + "claimed_ratio", c + "verdict")))
        else:
            figures.append(Figure(Phrase(f"- {_fixed(claim['claim'])}: **{{}}**"),
                                  (c + "verdict",)))
    figures.append(Figure(
        Phrase("PPO}} x learning rates {{{}}} x {} seeds on CartPole-v1"),
        ("seed_experiment.json:learning_rates", "seed_experiment.json:num_seeds"),
        lambda rates, seeds: [", ".join(f"{r:.2f}" if r < 0.1 else f"{r:.1f}" for r in rates),
                              seeds]))
    s = "seed_experiment.json:summary."
    figures.append(Figure(
        Phrase("(PPO with clip epsilon {:g} on CartPole and {:g} on Acrobot, as the notes)"),
        tuple(f"{s}{e}[algorithm=ppo,learning_rate=0.01].config.clip_eps"
              for e in ("CartPole-v1", "Acrobot-v1"))))
    figures.append(Figure(
        Phrase("mean reward of the previous {} episodes against episodes"),
        ("seed_experiment.json:window",)))
    figures.append(Figure(
        Phrase("thresholds are CartPole {:g} and Acrobot {:g}."),
        tuple(f"{s}{e}.0.threshold" for e in ("CartPole-v1", "Acrobot-v1"))))
    figures.append(Figure(
        Phrase("far above PPO's usual {} (its gentlest cell is {:.0f}x that)"),
        ("ppo_CartPole-v1.json:config.learning_rate", "seed_experiment.json:learning_rates"),
        lambda usual, rates: [sci(usual), min(rates) / usual]))
    b = "seed_experiment.json:budgets."
    figures.append(Figure(
        Phrase("(budgets per run: REINFORCE {}k / {}k step slots on CartPole / Acrobot, PPO {}k "
               "steps;"),
        (b + "CartPole-v1/reinforce", b + "Acrobot-v1/reinforce", b + "CartPole-v1/ppo"),
        lambda c, a, p: [c // 1000, a // 1000, p // 1000]))
    # a grid reused from rljax's cache would time an earlier run, not this one
    timing = ("seed_experiment.json:reused", "seed_experiment.json:grid_s",
              "seed_experiment.json:compile_s", "seed_experiment.json:run_s")

    def timed(reused, *seconds):
        return [holds(not reused, "took", "every grid ran afresh (none reused from the cache)"),
                *seconds]
    if "provenance" in experiment:
        figures.append(Figure(
            Phrase("6 programs) {} {:.0f} s on the 2-core Xeon ({:.0f} s compiling, {:.0f} s "
                   "running; 1-minute load average {:.1f} at the start, {:.1f} at the end)."),
            (*timing, *load_keys("seed_experiment.json", results)), timed))
    else:  # written before provenance: no load recorded
        figures.append(Figure(
            Phrase("6 programs) {} {:.0f} s on the 2-core Xeon ({:.0f} s compiling, {:.0f} s "
                   "running;"), timing, timed))
    return figures


def dqn_figures(results: Path) -> list[Figure]:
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
    d = "dqn_CartPole-v1.json:"
    k = d + "config."
    figures.append(Figure(
        Phrase("CartPole setting ({} envs, buffer {}, batch {}, lr {}, epsilon {:g} -> {:g} over {} "
               "steps, learning from {} steps, one gradient step per {} env steps, a target copy "
               "every {} env steps, Q-network {} ReLU;"),
        tuple(k + f for f in ("num_envs", "buffer_size", "batch_size", "learning_rate",
                              "epsilon_start", "epsilon_end", "epsilon_decay_steps",
                              "learning_starts", "train_frequency", "target_update_interval",
                              "hidden_sizes")),
        lambda envs, buffer, batch, lr, start, end, decay, starts, every, target, hidden: [
            envs, steps(buffer), batch, sci(lr), start, end, steps(decay), steps(starts), every,
            target, "-".join(map(str, hidden))]))
    figures.append(Figure(
        Phrase("`python -m benchmarks.dqn --env <env> --purejaxrl <checkout>` ({} seeds x {} steps, "
               "{} greedy episodes per seed;"),
        (d + "num_seeds", d + "config.total_timesteps", d + "eval_episodes"),
        lambda seeds, total, episodes: [seeds, steps(total), episodes]))
    # files written before provenance kept the load under other keys: a phrase per regenerated file
    cartpole, acrobot = (f"dqn_{e}.json" for e in ("CartPole-v1", "Acrobot-v1"))
    if _has_provenance(cartpole, results):
        figures.append(Figure(
            Phrase("PureJaxRL's DQN beside it on the same environments; 1-minute load average "
                   "{:.1f} at the start and {:.1f} at the end on CartPole"),
            load_keys(cartpole, results)))
    if _has_provenance(acrobot, results):
        figures.append(Figure(Phrase("at the end on CartPole, {:.1f} and {:.1f} on Acrobot; "
                                     "`results/dqn_*.json`"), load_keys(acrobot, results)))
    speed = "dqn_speed_CartPole-v1.json"
    figures.append(Figure(
        Phrase("(alternating, median\nof {} rounds, {}-core {}, 1-minute load average {:.1f} before "
               "and {:.1f} after;\n`results/dqn_speed_CartPole-v1.json`)"),
        (f"{speed}:rounds", f"{speed}:provenance.cores", f"{speed}:provenance.cpu", *load_keys(speed, results)),
        lambda rounds, cores, cpu, *loads: [rounds, cores, cpu_label(cpu), *loads]))
    for name, label in (("rljax", "rljax"), ("purejaxrl", "PureJaxRL")):
        p = f"dqn_speed_CartPole-v1.json:programs.{name}_"
        figures.append(Figure(Cell(DQN_SPEED, (label,), "1 seed"),
                              (p + "1_seed.env_steps_per_s",), lambda v: f"{v / 1e3:.1f}k"))
        figures.append(Figure(Cell(DQN_SPEED, (label,), "8 seeds (one program)"),
                              (p + "8_seeds.env_steps_per_s",), lambda v: f"{v / 1e3:.1f}k"))
    m = "dqn_CartPole-v1.json:rljax."
    figures.append(Figure(
        Phrase("Peak memory of the 8-seed run: {:.0f} MiB of output buffers (8 replay buffers and "
               "networks) and {:.1f} MiB of XLA scratch in the compiled program; {:.1f} GiB "
               "resident"),
        (m + "compiled_memory_8_seeds.output_size_mib", m + "compiled_memory_8_seeds.temp_size_mib",
         m + "peak_rss_mib_after_8_seed_run"),
        lambda out, temp, rss: [out, temp, rss / 1024]))
    return figures


def q_learning_figures(results: Path) -> list[Figure]:
    figures = []
    for name in ("4x4", "8x8"):
        r = f"q_learning.json:results.{name}."
        figures += [
            Figure(Cell(Q_LEARNING, (name,), "env steps per seed"), (r + "env_steps_per_seed",),
                   steps),
            Figure(Cell(Q_LEARNING, (name,), "learned greedy P(goal)"),
                   (r + "learned_success_exact",), mean_std),
            Figure(Cell(Q_LEARNING, (name,), "empirical (1000 episodes)"),
                   (r + "learned_success_empirical",), mean_std),
            Figure(Cell(Q_LEARNING, (name,), "Q*-greedy P(goal)"),
                   (r + "optimal_policy_success_exact",), "{:.3f}"),
            Figure(Cell(Q_LEARNING, (name,), "best possible within the limit"),
                   (r + "finite_horizon_optimum",), "{:.3f}"),
        ]
    q = "q_learning.json:results."
    figures.append(Figure(Phrase("`python -m benchmarks.q_learning` ({} seeds, gamma {:g};"),
                          (q + "4x4.num_seeds", q + "4x4.config.gamma")))
    figures.append(Figure(
        Phrase("On 8x8 the learned policies reach the goal {} than Q*'s own greedy policy:"),
        (q + "8x8.learned_success_exact", q + "8x8.optimal_policy_success_exact"),
        lambda learned, star: [holds(mean(learned) > star, "slightly more often",
                                     "the learned 8x8 policies beat Q*'s greedy policy")]))
    figures.append(Figure(Cell(Q_LEARNING, ("4x4",), "seeds optimal in every state"),
                          ("q_learning.json:results.4x4.learned_policy_optimal",),
                          lambda optimal: f"{sum(optimal)}/{len(optimal)}"))
    figures.append(Figure(Cell(Q_LEARNING, ("8x8",), "seeds optimal in every state"),
                          ("q_learning.json:results.8x8.learned_policy_optimal",
                           "q_learning.json:results.8x8.learned_optimal_action_fraction"),
                          lambda optimal, fraction: f"{sum(optimal)}/{len(optimal)} "
                          f"({min(fraction) * 100:.0f}-{max(fraction):.0%} of states)"))
    return figures


def sweep_figures(results: Path) -> list[Figure]:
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
    figures.append(Figure(
        Phrase("(`python -m benchmarks.sweep_scaling`: defaults, {} env steps per seed,"),
        ("sweep_scaling.json:scaling.0.steps_per_seed",), lambda n: [steps(n)]))
    if _has_provenance("sweep_scaling.json", results):  # files written before had no end load
        figures.append(Figure(
            Phrase("aggregate env steps/s; 1-minute load average {:.1f} at the start, {:.1f} at the "
                   "end;"), load_keys("sweep_scaling.json", results)))
    m = "sweep_scaling.json:memory"
    figures.append(Figure(
        Phrase("PPO {:.1f} MiB scratch + {:.1f} MiB outputs; DQN {:.1f} MiB scratch + {:.1f} MiB "
               "outputs ({} replay buffers)"),
        tuple(f"{m}[algo={a}].{f}" for a in ("ppo", "dqn") for f in ("temp_bytes", "output_bytes"))
        + (f"{m}[algo=dqn].seeds",),
        lambda *sizes_and_seeds: [size / 2**20 for size in sizes_and_seeds[:4]]
        + [sizes_and_seeds[4]]))
    figures.append(Figure(Phrase("Memory of a {}-seed sweep at the defaults"),
                          (f"{m}[algo=ppo].seeds",)))
    return figures


def _second_calls(runs: list[dict], devices: int) -> list[float]:
    """The second sweep call's wall seconds of each compile_time sweep run on `devices` devices."""
    return [r["calls"][1]["wall_s"] for r in runs if r["devices"] == devices]


def _sweep_spread(runs: list[dict]) -> list[Any]:
    """One device's second-call times, and the lowest and highest 1-device / 2-device ratio."""
    one, two = _second_calls(runs, 1), _second_calls(runs, 2)
    return [", ".join(f"{w:.2f}" for w in one), min(one) / max(two), max(one) / min(two)]


def compile_time_figures(results: Path) -> list[Figure]:
    c = "compile_time.json:"
    ppo = lambda seeds, options: f"{c}compile[program=ppo,seeds={seeds},options={options}].median_total_s"  # noqa: E731
    ratio = lambda name, seeds: f"{c}{name}.{seeds}"  # noqa: E731
    over_default = lambda program: f"{c}compile_rljax_options_over_xla_default.{program}"  # noqa: E731
    ir = lambda options: f"probes/opt_level_ir.json:programs.dqn_8_{options}.total_bytes"  # noqa: E731
    return [
        Figure(Phrase("compile_time: 1-minute load average {:.1f} at the start, {:.1f} at the end;"),
               load_keys("compile_time.json", results)),
        Figure(Phrase("--total-timesteps 40960` {:.1f} s cold, {:.1f} s warm;"),
               (c + "cli.0.cold_wall_s", c + "cli.0.warm_wall_s")),
        Figure(Phrase("`rljax reproduce --quick` {:.1f} s cold, {:.1f} s warm. The two"),
               (c + "cli.1.cold_wall_s", c + "cli.1.warm_wall_s")),
        Figure(Phrase("train runs wrote {}\nmetrics.csv files."), (c + "cli.0.identical_metrics_csv",),
               lambda same: [holds(same, "byte-identical", "the cold and warm runs' metrics.csv match")]),
        Figure(Phrase("(a plain `jax.jit(ppo.train)`) takes {:.1f} s\nfor 1 seed and {:.1f} s for 8 vmapped "
                      "seeds here, {:.2f}x and {:.2f}x PureJaxRL's"),
               (ppo(1, "xla_default"), ppo(8, "xla_default"), ratio("ppo_compile_over_purejaxrl", 1),
                ratio("ppo_compile_over_purejaxrl", 8))),
        Figure(Phrase("(8 vmapped DQN seeds: {:.1f} MB of optimised\nLLVM IR at -O3, {:.1f} MB at -O2,"),
               (ir("xla_default"), ir("rljax")), lambda *sizes: [size / 1e6 for size in sizes]),
        Figure(Phrase("With them PPO compiles in {:.1f} s and {:.1f} s, {:.2f}x and {:.2f}x\nPureJaxRL's as "
                      "its users compile it ({:.2f}x and {:.2f}x PureJaxRL's with the same options)"),
               (ppo(1, "rljax"), ppo(8, "rljax"),
                ratio("ppo_compile_rljax_options_over_purejaxrl_default", 1),
                ratio("ppo_compile_rljax_options_over_purejaxrl_default", 8),
                ratio("ppo_compile_over_purejaxrl_both_rljax_options", 1),
                ratio("ppo_compile_over_purejaxrl_both_rljax_options", 8))),
        Figure(Phrase("XLA's defaults they take PPO's compile to {:.2f}x and {:.2f}x, DQN's to {:.2f}x and "
                      "{:.2f}x, REINFORCE's\nto {:.2f}x and {:.2f}x (1 and 8 seeds)"),
               tuple(over_default(f"{program}_{seeds}") for program in ("ppo", "dqn", "reinforce")
                     for seeds in (1, 8))),
        Figure(Phrase("medians of 3 alternating rounds in one process): PPO {:.2f}x and {:.2f}x,\nREINFORCE "
                      "{:.2f}x and {:.2f}x, DQN {:.2f}x and {:.2f}x. The 8-seed"),
               tuple(f"probes/opt_level.json:comparison.{program}_{seeds}.run_rljax_over_default"
                     for program in ("ppo", "reinforce", "dqn") for seeds in (1, 8))),
        Figure(Phrase("`results/probes/opt_level_dqn_8_seeds.json`), gave {:.2f}x, and"),
               ("probes/opt_level_dqn_8_seeds.json:comparison.dqn_8.run_rljax_over_default",)),
        Figure(Phrase("They give the same bits, except {} vmapped DQN seeds, whose last bits differ (the same\n"
                      "HLO;"), ("probes/opt_level.json:comparison",),
               lambda comparison: [holds(
                   [k for k, v in comparison.items() if not v["same_bits"]] == ["dqn_8"]
                   and all(v["same_optimised_hlo"] for v in comparison.values()), "8",
                   "only 8-seed DQN's bits differ between the option sets, with the same HLO")]),
        Figure(Phrase("runs in {:.2f} s on one\nCPU device and {:.2f} s on two, {:.2f}x (median of {} alternating"),
               (c + "sweep.median_second_call_wall_s.1", c + "sweep.median_second_call_wall_s.2",
                c + "sweep.second_call_speedup_2_devices", c + "sweep.runs"),
               lambda one, two, speedup, runs: [one, two, speedup, len(runs) // 2]),
        Figure(Phrase("(two devices' second calls took {} s)"), (c + "sweep.runs",),
               lambda runs: [", ".join(f"{w:.2f}" for w in _second_calls(runs, 2))]),
        Figure(Phrase("one device's second calls took {} s, so the speed-up lies between\n{:.1f}x "
                      "and {:.1f}x from run to run"), (c + "sweep.runs",), _sweep_spread),
        Figure(Phrase("in a process pinned to one core, takes {:.2f} s, and the two-device\ncall {:.2f}x "
                      "that; one device alone already keeps {:.2f} cores busy"),
               (c + "sweep.per_core_bound.median_second_call_wall_s",
                c + "sweep.per_core_bound.two_devices_over_bound",
                c + "sweep.median_second_call_cores_busy.1")),
        Figure(Phrase("8 x 100 greedy episodes timed alone take {:.3f} s\non one device and {:.3f} s on two, "
                      "{:.1f}% and {:.1f}% of the call."),
               (c + "sweep.evaluation_alone_s.1", c + "sweep.evaluation_alone_s.2",
                c + "sweep.evaluation_share_of_second_call.1", c + "sweep.evaluation_share_of_second_call.2"),
               lambda one, two, share_one, share_two: [one, two, 100 * share_one, 100 * share_two]),
    ]


def import_time_figures(results: Path) -> list[Figure]:
    if not (results / "import_time.json").exists():
        return []
    i = "import_time.json:"
    return [
        Figure(Phrase("`import rljax.envs` takes {:.2f} s after jax, against {:.2f} s with gymnax"),
               (i + "cases.rljax_envs.after_jax_s", i + "cases.gymnax_first.after_jax_s")),
        Figure(Phrase("median of {} fresh processes each;"), (i + "rounds",)),
        Figure(Phrase("import_time: 1-minute load average {:.1f} at the start, {:.1f} at the end)"),
               load_keys("import_time.json", results)),
    ]


def compile_anatomy_figures(results: Path) -> list[Figure]:
    if not (results / "probes" / "compile_anatomy.json").exists():
        return []
    a = "probes/compile_anatomy.json:programs[program={},variant=default].{}"
    return [
        Figure(Phrase("of PPO's {:.1f} s in XLA, {:.1f} s is generating\nthe kernels' machine code, against "
                      "{:.1f} s of PureJaxRL's {:.1f} s;"),
               (a.format("ppo", "median_total_xla_s"), a.format("ppo", "median_llvm_codegen_s"),
                a.format("purejaxrl_ppo", "median_llvm_codegen_s"),
                a.format("purejaxrl_ppo", "median_total_xla_s"))),
        Figure(Phrase("and rljax's PPO has {} of them to PureJaxRL's {} (benchmarks/README.md"),
               (a.format("ppo", "distinct_fusions"), a.format("purejaxrl_ppo", "distinct_fusions"))),
    ]


def cpu_label(cpu: str) -> str:
    """A results file's CPU model as README names it: "Intel Xeon", "AMD EPYC"."""
    if "Xeon" in cpu:
        return "Intel Xeon"
    return cpu.replace("(R)", "").replace("(TM)", "").strip()


def target_text(target: float | None, floor: float | None) -> str:
    """A cell: the issue's target for a row ("mean >= 490, every seed >= 450"), or "reported"."""
    if target is None:
        return "reported"
    return f"mean >= {target:g}" + ("" if floor is None else f", every seed >= {floor:g}")


def met_text(meets: bool | None) -> str:
    return "-" if meets is None else ("yes" if meets else "**no**")


def seed_summary_cells(table: str, row: tuple[str, ...], r: str, worst: str) -> list[Figure]:
    """A many-seed cell's columns (robustness and presets tables): mean, IQM [95% CI], the worst
    seed (column `worst`), the target and whether it was met, from the entry at key prefix `r`."""
    return [
        Figure(Cell(table, row, "mean"), (r + "mean",), "{:.1f}"),
        Figure(Cell(table, row, "IQM [95% CI]"), (r + "iqm", r + "iqm_ci95"),
               lambda v, ci: f"{v:.1f} [{ci[0]:.1f}, {ci[1]:.1f}]"),
        Figure(Cell(table, row, worst), (r + "min",), "{:.1f}"),
        Figure(Cell(table, row, "target"), (r + "target_mean", r + "target_floor"), target_text),
        Figure(Cell(table, row, "met"), (r + "meets_target",), met_text),
    ]


def robustness_figures(results: Path) -> list[Figure]:
    if not (results / "robustness.json").exists():
        return []
    cells = json.loads((results / "robustness.json").read_text())["cells"]
    figures = []
    for name in cells:
        algo, env = name.split("/")
        row = (ROBUSTNESS_ROWS[algo], env)
        r = f"robustness.json:cells.{name}."
        figures += seed_summary_cells(ROBUSTNESS, row, r, "worst seed")
    figures += [Figure(Phrase("(`python -m benchmarks.robustness`; 1-minute load average {:.1f} at "
                              "the start, {:.1f} at the end;"), load_keys("robustness.json", results))]
    if (results / "probes" / "reinforce_noise_drift.json").exists():
        n = "probes/reinforce_noise_drift.json:"
        figures += [
            Figure(Phrase("reaches the goal in about {:.1%} of 500-step episodes"),
                   (n + "uniform_policy_success_rate",)),
            Figure(Phrase("the policy\n  still random-walks away from uniform ({} of {} seeds below half the uniform entropy)"),
                   (n + "seeds_below_half_uniform", n + "num_seeds")),
        ]
    return figures


def time_to_solve_row(row: str, r: str, budget: str) -> list[Figure]:
    """The time-to-solve table's row `row`, from the entry at key prefix `r` (its budget under
    `budget`: rljax's cells and SB3's name it differently)."""
    where = lambda column: Cell(TIME_TO_SOLVE, (row,), column)  # noqa: E731
    return [
        Figure(where("env steps per seed"), (r + budget,), steps),
        Figure(where("mean"), (r + "mean",), "{:.1f}"),
        Figure(where("lowest seed"), (r + "min",), "{:.1f}"),
        Figure(where("wall-clock s, compile included"), (r + "wall_s", r + "solved_every_seed"),
               lambda wall, solved: f"{wall:.0f}" if solved else f"{wall:.0f} (not solved)"),
    ]


def preset_figures(results: Path) -> list[Figure]:
    if not (results / "presets.json").exists():
        return []
    data = json.loads((results / "presets.json").read_text())
    figures = []
    for name in data["cells"]:
        algo, env = name.split("/")
        row = (PRESET_ROWS[algo], env)
        r = f"presets.json:cells.{name}."
        figures.append(Figure(Cell(PRESETS, row, "budget"), (r + "env_steps_budget",), steps))
        figures += seed_summary_cells(PRESETS, row, r, "lowest seed")
        if env == "CartPole-v1":
            figures += time_to_solve_row(f"rljax {PRESET_ROWS[algo]} (tuned)", r, "env_steps_budget")
    for algo in data.get("stable_baselines3", {}).get("algorithms", {}):
        figures += time_to_solve_row(f"SB3 {algo.upper()} (zoo)",
                                     f"presets.json:stable_baselines3.algorithms.{algo}.", "timesteps")
    figures += [Figure(Phrase("(`python -m benchmarks.presets --sb3-python <venv>`; 1-minute load "
                              "average {:.1f} at the start, {:.1f} at the end;"),
                       load_keys("presets.json", results))]
    return figures


def speed_figures(results: Path) -> list[Figure]:
    figures = []
    files = [(algo, env_id, f"{algo}_speed_{env_id}.json") for algo in ("ppo", "dqn")
             for env_id in ("CartPole-v1", "Acrobot-v1")]
    for algo, env_id, name in files:
        row = (algo.upper(), env_id)
        p = f"{name}:programs."
        for column, program in (("rljax 1 seed", "rljax_1_seed"), ("PureJaxRL 1 seed", "purejaxrl_1_seed"),
                                ("rljax 8 seeds", "rljax_8_seeds"),
                                ("PureJaxRL 8 seeds", "purejaxrl_8_seeds")):
            figures.append(Figure(Cell(SPEED, row, column), (p + program + ".env_steps_per_s",), rate))
        for column, label in (("1 seed ratio", "1_seed"), ("8 seeds ratio", "8_seeds")):
            figures.append(Figure(Cell(SPEED, row, column),
                                  (f"{name}:speed_ratio_rljax_over_purejaxrl.{label}",), "{:.2f}x"))
        figures.append(Figure(Cell(SPEED, row, "rljax 8 seeds / 1 seed"),
                              (f"{name}:rljax_many_over_one_seed.8_seeds",), "{:.2f}x"))
    first = files[0][2]
    loads = [key for _, _, name in files for key in load_keys(name, results)]
    figures.append(Figure(
        Phrase("<checkout>`: {} PPO and {} DQN env steps per seed; {}-core {}, one CPU device, jax\n"
               "{}, 1-minute load average between {:.1f} and {:.1f};"),
        (f"{first}:env_steps_per_seed", f"{files[2][2]}:env_steps_per_seed",
         f"{first}:provenance.cores", f"{first}:provenance.cpu", f"{first}:provenance.versions.jax", *loads),
        lambda ppo_steps, dqn_steps, cores, cpu, jax_version, *values: [
            f"{ppo_steps:,}", f"{dqn_steps:,}", cores, cpu_label(cpu), jax_version, min(values),
            max(values)]))
    figures.append(Figure(
        Phrase("runs, median of {} rounds"), (f"{first}:rounds",)))
    r = "dqn_roofline.json:purejaxrl_over_floor."
    figures.append(Figure(
        Phrase("as many gradient steps, 8 seeds)\nruns only {:.2f}x faster than PureJaxRL's whole "
               "8-seed run"),
        (f"{r}8.products_only",)))
    figures.append(Figure(
        Phrase("results/dqn_roofline.json; {:.2f}x at 1 seed, where rljax's own gradient steps alone\n"
               "allow {:.2f}x)"),
        (f"{r}1.products_only", f"{r}1.gradient_steps_only")))
    figures.append(Figure(
        Phrase("they alone would allow {:.2f}x\nPureJaxRL at 1 seed and {:.2f}x at 8"),
        ("ppo_roofline.json:purejaxrl_over_floor.1.products_only",
         "ppo_roofline.json:purejaxrl_over_floor.8.products_only")))
    m = "memory.json:"
    mib = lambda *values: [v / 2**20 for v in values]  # noqa: E731
    figures.append(Figure(
        Phrase("PPO {:.1f} MiB of XLA scratch ({:.1f} before\nthese changes; the pre-drawn "
               "randomness of a rollout) and a peak RSS of {:.0f} MiB ({:.0f} before); DQN\n"
               "{:.1f} MiB scratch ({:.1f} before: 64 iterations' random numbers) and {:.0f} MiB "
               "({:.0f} before)."),
        tuple(f"{m}{block}programs.{algo}.{field}" for algo in ("ppo", "dqn")
              for field in ("temp_bytes", "peak_rss_bytes") for block in ("", "baseline."))
        and (f"{m}programs.ppo.temp_bytes", f"{m}baseline.programs.ppo.temp_bytes",
             f"{m}programs.ppo.peak_rss_bytes", f"{m}baseline.programs.ppo.peak_rss_bytes",
             f"{m}programs.dqn.temp_bytes", f"{m}baseline.programs.dqn.temp_bytes",
             f"{m}programs.dqn.peak_rss_bytes", f"{m}baseline.programs.dqn.peak_rss_bytes"),
        mib))
    return figures


def figures(results: Path = RESULTS) -> list[Figure]:
    """Every figure README quotes from a results file (some depend on what the files hold)."""
    results = Path(results)
    return [
        *parity_figures(results), *throughput_figures(results), *algorithm_figures(results),
        *ppo_figures(results), *reinforce_figures(results), *experiment_figures(results),
        *quick_verdict_figures(results),
        *dqn_figures(results), *q_learning_figures(results), *sweep_figures(results),
        *compile_time_figures(results), *compile_anatomy_figures(results),
        *import_time_figures(results),
        *robustness_figures(results), *preset_figures(results),
        *speed_figures(results),
    ]


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.readme_figures", description=__doc__.splitlines()[0])
    action = parser.add_mutually_exclusive_group(required=True)
    action.add_argument("--check", action="store_true",
                        help="list the figures README gets wrong or cannot place, exit 1 if any "
                             "(figures whose results file does not exist yet are listed only)")
    action.add_argument("--write", action="store_true",
                        help="rewrite every figure in README from the results files")
    parser.add_argument("--readme", type=Path, default=README)
    parser.add_argument("--results", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    text = args.readme.read_text()
    figure_list = figures(args.results)
    if args.write:
        try:
            new, report = rewrite(text, figure_list, args.results)
        except LocationError as error:
            print(error, file=sys.stderr)
            return 1
        if new != text:
            args.readme.write_text(new)
        changed = sum(a != b for a, b in zip(text.splitlines(), new.splitlines()))
        print(f"{args.readme}: {changed} lines changed, {len(figure_list) - len(report.missing)} "
              f"figures from {args.results}")
        for line in report.missing:
            print("  left as it was:", line)
        return 0
    report = check(text, figure_list, args.results)
    for kind, lines in (("wrong", report.wrong), ("missing", report.missing),
                        ("broken", report.broken)):
        for line in lines:
            print(f"{kind}: {line}")
    bad = len(report.wrong) + len(report.broken)
    print(f"{len(figure_list) - bad - len(report.missing)} of {len(figure_list)} figures match "
          f"{args.results}; {bad} differ or cannot be found; {len(report.missing)} have no "
          "results file yet")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
