"""Environment steps per second: rljax's envs and gymnax's (jit + lax.scan) against Gymnasium's numpy envs.

Each implementation steps N environments with uniformly random actions, auto-resetting:
- JAX (rljax, gymnax): one compiled program = reset N envs, then `lax.scan` over T steps of
  `vmap(env.step)`, actions sampled inside the scan. Compile time (`.lower().compile()`) is
  reported apart from run time (one call per round, `block_until_ready`).
- rljax-step-batch: the same scan over `env.step_batch` (N envs in one call, auto-reset states
  drawn only for the envs whose episode ended), the counterpart of Gymnasium's numpy vector env.
- rljax-rollout: the same steps through `rljax.core.rollout.rollout` (what training uses), in blocks
  of 128 steps whose actions and step keys are drawn before each block's scan, and the auto-reset
  states too below `rollout.RESETS_WHERE_DONE_MIN_ENVS` envs (from there on `step_batch`).
- Gymnasium: `make_vec(id, N, vectorization_mode="sync")` (a Python loop over N envs),
  for CartPole also `vectorization_mode="vector_entry_point"` (numpy-vectorized
  CartPoleVectorEnv), and `gymnasium.make(id)` at N = 1; each round is time-boxed.

For each env and N every implementation is prepared (compiled, made) first; then 5 rounds each
time every implementation once, in turn, and each rate is the median over the rounds, so that
the host's drift falls on all of them alike.

    python -m benchmarks.env_throughput                 # full table, a few minutes
    python -m benchmarks.env_throughput --steps-budget 8388608 --repeats 5   # steadier figures
    python -m benchmarks.env_throughput --quick         # small N, short runs (~30 s)
    python -m benchmarks.env_throughput --envs CartPole-v1 --num-envs 1 1024
    python -m benchmarks.env_throughput --reset-crossover   # the rollout's two reset draws, 16..4096 envs

Prints a table and writes results/env_throughput.json (provenance: command, commit, versions,
machine, load before and after; every figure). `--reset-crossover` instead times
`rljax.core.rollout.rollout` with every env's reset drawn ahead against resets drawn where an episode
ended, both compiled in one process and timed alternating, and writes
results/env_reset_crossover.json: where `rollout.RESETS_WHERE_DONE_MIN_ENVS` comes from.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from rljax.tools import machine as provenance_lib

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]

ENV_IDS = ("CartPole-v1", "Acrobot-v1")
NUM_ENVS = (1, 64, 1024, 4096)
JAX_IMPLS = ("rljax", "rljax-step-batch", "rljax-rollout", "gymnax")
ROLLOUT_BLOCK = 128  # steps per rljax.core.rollout call in "rljax-rollout" (its draws are per call)
GYM_IMPLS = ("gymnasium-sync", "gymnasium-vector", "gymnasium-single")


# ----------------------------------------------------------------------------- JAX envs


def make_jax_env(impl: str, env_id: str) -> tuple[Any, Any]:
    """`(env, params)` from rljax or from gymnax itself."""
    if impl in ("rljax", "rljax-step-batch", "rljax-rollout"):
        import rljax

        return rljax.make(env_id)
    import gymnax

    return gymnax.make(env_id)


def random_rollout(
    env: Any, params: Any, num_envs: int, num_steps: int, batch: bool = False
) -> Callable:
    """`run(key) -> (final obs [N, ...], reward sums [N], episodes ended [N])`.

    Resets `num_envs` envs, then scans `num_steps` steps of the vmapped env (`batch`: of
    `env.step_batch`) under uniform random actions drawn inside the scan. The summaries keep
    XLA from dropping any work.
    """
    reset = jax.vmap(env.reset, in_axes=(0, None))
    step = env.step_batch if batch else jax.vmap(env.step, in_axes=(0, 0, 0, None))

    def run(key: jax.Array):
        key, reset_key = jax.random.split(key)
        obs, state = reset(jax.random.split(reset_key, num_envs), params)

        def body(carry, _):
            key, state, obs, reward_sum, episodes = carry
            key, action_key, step_key = jax.random.split(key, 3)
            action = jax.random.randint(action_key, (num_envs,), 0, env.num_actions)
            obs, state, reward, terminated, truncated, _ = step(
                jax.random.split(step_key, num_envs), state, action, params
            )
            done = jnp.logical_or(terminated, truncated)
            return (key, state, obs, reward_sum + reward, episodes + done), None

        carry = (
            key,
            state,
            obs,
            jnp.zeros((num_envs,), jnp.result_type(float)),
            jnp.zeros((num_envs,), jnp.int32),
        )
        (_, _, obs, reward_sum, episodes), _ = jax.lax.scan(body, carry, None, num_steps)
        return obs, reward_sum, episodes

    return run


def library_rollout(env: Any, params: Any, num_envs: int, num_steps: int) -> Callable:
    """`run(key)` as `random_rollout`, through `rljax.core.rollout.rollout`: blocks of
    ROLLOUT_BLOCK steps, each drawing its actions and auto-reset states before its scan (what
    training does). Steps `num_steps` rounded down to whole blocks (at least one)."""
    from rljax.core.rollout import init_runner, rollout

    block = min(num_steps, ROLLOUT_BLOCK)
    num_blocks = max(1, num_steps // block)
    num_actions = env.num_actions

    def noise(key):
        return jax.random.randint(key, (num_envs,), 0, num_actions)

    def policy(_, obs, action):
        return action, None

    def run(key: jax.Array):
        key, reset_key = jax.random.split(key)
        runner = init_runner(reset_key, env, params, num_envs)

        def body(carry, block_key):
            runner, reward_sum, episodes = carry
            runner, transitions, completed = rollout(
                block_key, runner, policy, None, env, params, block, policy_noise=noise)
            return (runner, reward_sum + transitions.reward.sum(0),
                    episodes + completed.done.sum(0)), None

        carry = (runner, jnp.zeros((num_envs,), jnp.result_type(float)),
                 jnp.zeros((num_envs,), jnp.int32))
        (runner, reward_sum, episodes), _ = jax.lax.scan(
            body, carry, jax.random.split(key, num_blocks))
        return runner.obs, reward_sum, episodes

    run.num_steps = num_blocks * block
    return run


def prepare_jax(impl: str, env_id: str, num_envs: int, num_steps: int) -> "Timer":
    """Compile the program (timed), call it once; the Timer then times one call per round."""
    env, params = make_jax_env(impl, env_id)
    key = jax.random.key(0)
    start = time.perf_counter()
    if impl == "rljax-rollout":
        program = library_rollout(env, params, num_envs, num_steps)
    else:
        program = random_rollout(env, params, num_envs, num_steps, impl == "rljax-step-batch")
    num_steps = getattr(program, "num_steps", num_steps)
    compiled = jax.jit(program).lower(key).compile()
    compile_s = time.perf_counter() - start
    jax.block_until_ready(compiled(key))  # first call: buffer allocation etc.

    def one_round(round_index: int) -> tuple[int, float]:
        start = time.perf_counter()
        jax.block_until_ready(compiled(jax.random.key(round_index + 1)))
        return num_steps, time.perf_counter() - start

    return Timer(num_envs, one_round, compile_s, lambda: None)


class Timer(NamedTuple):
    """One implementation at one N, ready to time: `one_round(i) -> (steps, seconds)`."""

    num_envs: int
    one_round: Callable[[int], tuple[int, float]]
    compile_s: float | None
    close: Callable[[], None]


def measure_rounds(timers: dict[str, Timer], rounds: int) -> dict[str, dict[str, Any]]:
    """`rounds` rounds, each timing every implementation once in turn (so that the host's
    drift falls on all alike); per implementation the median rate over the rounds."""
    runs: dict[str, list[tuple[int, float]]] = {impl: [] for impl in timers}
    for round_index in range(rounds):
        for impl, timer in timers.items():
            runs[impl].append(timer.one_round(round_index))
    figures = {}
    for impl, timer in timers.items():
        timer.close()
        rates = [steps * timer.num_envs / seconds for steps, seconds in runs[impl]]
        figures[impl] = {
            "num_steps": runs[impl][0][0],
            "env_steps": runs[impl][0][0] * timer.num_envs,
            "compile_s": timer.compile_s,
            "run_s": [seconds for _, seconds in runs[impl]],
            "rates": rates,
            "steps_per_second": float(np.median(rates)),
        }
    return figures


CROSSOVER_NUM_ENVS = (16, 64, 128, 256, 512, 1024, 4096)


def measure_crossover(
    env_id: str, num_envs: int, num_steps: int, repeats: int
) -> dict[str, Any]:
    """`rljax.core.rollout.rollout` at `num_envs` with every reset drawn ahead ("ahead") and with
    resets drawn where an episode ended ("where-done"): same episodes, env steps/s of each
    (best of `repeats` calls, alternating)."""
    from rljax.core import rollout as rollout_lib

    env, params = make_jax_env("rljax-rollout", env_id)
    key = jax.random.key(0)
    saved = rollout_lib.RESETS_WHERE_DONE_MIN_ENVS
    compiled = {}
    try:
        for draw, threshold in (("ahead", num_envs + 1), ("where-done", num_envs)):
            rollout_lib.RESETS_WHERE_DONE_MIN_ENVS = threshold  # read while tracing
            program = library_rollout(env, params, num_envs, num_steps)
            compiled[draw] = jax.jit(program).lower(key).compile()
    finally:
        rollout_lib.RESETS_WHERE_DONE_MIN_ENVS = saved
    first = {draw: jax.block_until_ready(fn(key)) for draw, fn in compiled.items()}
    same_episodes = bool(np.array_equal(first["ahead"][2], first["where-done"][2]))
    times: dict[str, list[float]] = {draw: [] for draw in compiled}
    for repeat in range(repeats):
        for draw, fn in compiled.items():
            start = time.perf_counter()
            jax.block_until_ready(fn(jax.random.key(repeat + 1)))
            times[draw].append(time.perf_counter() - start)
    steps = program.num_steps * num_envs
    rates = {draw: steps / min(run_s) for draw, run_s in times.items()}
    return {
        "env_id": env_id, "num_envs": num_envs, "env_steps": steps,
        "same_episode_counts": same_episodes,
        "episodes_per_env_step": float(np.asarray(first["ahead"][2]).sum()) / steps,
        "ahead_run_s": times["ahead"], "where_done_run_s": times["where-done"],
        "ahead_steps_per_second": rates["ahead"],
        "where_done_steps_per_second": rates["where-done"],
        "where_done_over_ahead": rates["where-done"] / rates["ahead"],
    }


def crossover_main(args: argparse.Namespace, machine: dict[str, Any]) -> dict[str, Any]:
    """--reset-crossover: `measure_crossover` for every env and N; the table and the file."""
    num_envs_list = args.num_envs or list(CROSSOVER_NUM_ENVS)
    budget = args.steps_budget or 2**21
    repeats = args.repeats or 5
    rows = []
    print(f"{'env':<12} {'N':>5} | {'ahead':>8} {'where-done':>10} | {'ratio':>6} | episodes/step")
    for env_id in args.envs:
        for num_envs in num_envs_list:
            num_steps = int(np.clip(budget // num_envs, 256, 32768))
            row = measure_crossover(env_id, num_envs, num_steps, repeats)
            rows.append(row)
            print(f"{env_id:<12} {num_envs:>5} | {fmt_rate(row['ahead_steps_per_second']):>8}"
                  f" {fmt_rate(row['where_done_steps_per_second']):>10} |"
                  f" {row['where_done_over_ahead']:>5.2f}x | {row['episodes_per_env_step']:.4f}"
                  f"{'' if row['same_episode_counts'] else '  (episode counts differ!)'}",
                  flush=True)
    provenance_lib.finish(machine)
    return {"provenance": machine, "settings": {"steps_budget": budget, "repeats": repeats,
                                                "rollout_block": ROLLOUT_BLOCK}, "rows": rows}


# ----------------------------------------------------------------------------- Gymnasium


def make_gym_env(impl: str, env_id: str, num_envs: int) -> Any:
    import gymnasium

    if impl == "gymnasium-single":
        return gymnasium.make(env_id)
    mode = {"gymnasium-sync": "sync", "gymnasium-vector": "vector_entry_point"}[impl]
    return gymnasium.make_vec(env_id, num_envs=num_envs, vectorization_mode=mode)


def gym_supports(impl: str, env_id: str, num_envs: int) -> bool:
    """Which Gymnasium variants exist: CartPole alone has a numpy vector env; single is N = 1."""
    if impl == "gymnasium-vector":
        return env_id == "CartPole-v1"
    if impl == "gymnasium-single":
        return num_envs == 1
    return True


def prepare_gym(impl: str, env_id: str, num_envs: int, seconds: float, max_steps: int) -> Timer:
    """Make and reset the env, warm it up; each round then steps it for `seconds` (or
    `max_steps` calls), the env carried on from round to round."""
    env = make_gym_env(impl, env_id, num_envs)
    rng = np.random.default_rng(0)
    num_actions = int(
        env.single_action_space.n if impl != "gymnasium-single" else env.action_space.n
    )
    actions = rng.integers(0, num_actions, size=(1024, num_envs))
    env.reset(seed=0)
    single = impl == "gymnasium-single"

    def one_step(i: int) -> None:
        if single:
            _, _, terminated, truncated, _ = env.step(int(actions[i % 1024, 0]))
            if terminated or truncated:
                env.reset()
        else:
            env.step(actions[i % 1024])

    for i in range(min(10, max_steps)):  # warm-up
        one_step(i)

    def one_round(round_index: int) -> tuple[int, float]:
        calls = 0
        start = time.perf_counter()
        while calls < max_steps:
            one_step(calls)
            calls += 1
            if calls % 16 == 0 and time.perf_counter() - start > seconds:
                break
        return calls, time.perf_counter() - start

    return Timer(num_envs, one_round, None, env.close)


# ----------------------------------------------------------------------------- report


def fmt_rate(rate: float | None) -> str:
    if rate is None:
        return "-"
    if rate >= 1e6:
        return f"{rate / 1e6:.2f}M"
    if rate >= 1e3:
        return f"{rate / 1e3:.1f}k"
    return f"{rate:.0f}"


def fmt_ratio(a: float | None, b: float | None) -> str:
    return "-" if a is None or b is None else f"{a / b:.2f}x" if a / b < 100 else f"{a / b:.0f}x"


def print_table(results: list[dict[str, Any]]) -> None:
    rate = {(r["env_id"], r["impl"], r["num_envs"]): r["steps_per_second"] for r in results}
    compile_s = {(r["env_id"], r["impl"], r["num_envs"]): r["compile_s"] for r in results}
    keys = sorted({(r["env_id"], r["num_envs"]) for r in results}, key=lambda k: (ENV_IDS.index(k[0]) if k[0] in ENV_IDS else 99, k[1]))
    header = (
        f"{'env':<12} {'N':>5} | {'rljax':>8} {'batch':>8} {'rollout':>8} {'gymnax':>8}"
        f" {'gym sync':>9} {'gym vec':>8} {'gym 1':>7} | {'/gymnax':>7} {'/sync':>7} {'/vec':>7}"
        f" {'batch/vec':>9} {'roll/vec':>8} | {'compile s':>9}"
    )
    print("environment steps per second (random actions, auto-reset)")
    print(header)
    print("-" * len(header))
    for env_id, n in keys:
        get = lambda impl: rate.get((env_id, impl, n))  # noqa: E731
        ours = get("rljax")
        c = compile_s.get((env_id, "rljax", n))
        print(
            f"{env_id:<12} {n:>5} | {fmt_rate(ours):>8} {fmt_rate(get('rljax-step-batch')):>8}"
            f" {fmt_rate(get('rljax-rollout')):>8} {fmt_rate(get('gymnax')):>8}"
            f" {fmt_rate(get('gymnasium-sync')):>9} {fmt_rate(get('gymnasium-vector')):>8}"
            f" {fmt_rate(get('gymnasium-single')):>7} | {fmt_ratio(ours, get('gymnax')):>7}"
            f" {fmt_ratio(ours, get('gymnasium-sync')):>7}"
            f" {fmt_ratio(ours, get('gymnasium-vector')):>7}"
            f" {fmt_ratio(get('rljax-step-batch'), get('gymnasium-vector')):>9}"
            f" {fmt_ratio(get('rljax-rollout'), get('gymnasium-vector')):>8} | "
            f"{'-' if c is None else f'{c:.2f}':>9}"
        )
    print("ratios are rljax's steps/s over the other's (batch/vec: env.step_batch's, roll/vec: "
          "rljax.core.rollout's); compile s is rljax's XLA compile time; batch = env.step_batch, one "
          "call per step; rollout = rljax.core.rollout, randomness drawn per 128-step block")


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.env_throughput",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="N in {1, 64}, short runs (~30 s)")
    parser.add_argument("--envs", nargs="+", default=list(ENV_IDS), choices=ENV_IDS)
    parser.add_argument("--num-envs", nargs="+", type=int, default=None, help="N values")
    parser.add_argument(
        "--impls", nargs="+", default=list(JAX_IMPLS + GYM_IMPLS), choices=JAX_IMPLS + GYM_IMPLS
    )
    parser.add_argument(
        "--steps-budget", type=int, default=None,
        help="env steps per JAX measurement (T = budget / N, clamped); default 2**21, quick 2**18",
    )
    parser.add_argument("--repeats", type=int, default=None,
                        help="rounds (each times every implementation once, in turn; the median "
                             "is kept); default 5, quick 2; --reset-crossover: calls, best kept")
    parser.add_argument("--gym-seconds", type=float, default=None, help="time box per Gymnasium run")
    parser.add_argument("--reset-crossover", action="store_true",
                        help="time the rollout's two ways of drawing resets (see the docstring)")
    parser.add_argument("--out", default=None,
                        help="default results/env_throughput.json (--reset-crossover: "
                             "results/env_reset_crossover.json)")
    args = parser.parse_args(argv)
    if args.out is None:
        name = "env_reset_crossover.json" if args.reset_crossover else "env_throughput.json"
        args.out = str(REPO_ROOT / "results" / name)

    num_envs_list = args.num_envs or ([1, 64] if args.quick else list(NUM_ENVS))
    budget = args.steps_budget or (2**18 if args.quick else 2**21)
    repeats = args.repeats or (2 if args.quick else 5)
    gym_seconds = args.gym_seconds or (0.5 if args.quick else 1.0)
    min_steps, max_steps = (100, 20_000) if args.quick else (200, 200_000)

    machine = provenance_lib.provenance(argv=None if argv is None else [sys.argv[0], *argv])
    print(
        f"{machine['cpu']}, {machine['cores']} cores, jax {machine['versions']['jax']},"
        f" load average {machine['load_average_before']}"
    )
    if args.reset_crossover:
        return write_report(crossover_main(args, machine), args.out)
    results = []
    for env_id in args.envs:
        for num_envs in num_envs_list:
            timers = {}
            for impl in args.impls:
                if impl in JAX_IMPLS:
                    num_steps = int(np.clip(budget // num_envs, min_steps, max_steps))
                    timers[impl] = prepare_jax(impl, env_id, num_envs, num_steps)
                elif gym_supports(impl, env_id, num_envs):
                    timers[impl] = prepare_gym(impl, env_id, num_envs, gym_seconds, max_steps)
            for impl, figures in measure_rounds(timers, repeats).items():
                results.append({"env_id": env_id, "impl": impl, "num_envs": num_envs, **figures})
                compile_text = (
                    "" if figures["compile_s"] is None else f", compile {figures['compile_s']:.2f} s"
                )
                print(
                    f"  {env_id} {impl} N={num_envs}: {fmt_rate(figures['steps_per_second'])}"
                    f" steps/s ({figures['env_steps']} steps per round{compile_text})",
                    flush=True,
                )
    print()
    print_table(results)
    provenance_lib.finish(machine)
    report = {
        "provenance": machine,
        "settings": {
            "quick": args.quick,
            "steps_budget": budget,
            "repeats": repeats,
            "gym_seconds": gym_seconds,
        },
        "results": results,
    }
    return write_report(report, args.out)


def write_report(report: dict[str, Any], path: str) -> dict[str, Any]:
    """Write `report` as JSON to `path` (folders made); returns it."""
    out = pathlib.Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {out}")
    return report


if __name__ == "__main__":
    main()
