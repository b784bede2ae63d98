#!/usr/bin/env python
"""PPO at the defaults: 8 vmapped seeds, greedy evaluation, throughput, and PureJaxRL beside it.

    python -m benchmarks.ppo --env CartPole-v1
    python -m benchmarks.ppo --env Acrobot-v1 --purejaxrl /work/peers/purejaxrl
    python -m benchmarks.ppo --env CartPole-v1 --profile      # where an iteration's time goes
    python -m benchmarks.ppo --env CartPole-v1 --objective kl_penalty   # or --objective none

Writes results/ppo_<env>.json (figures + provenance) and results/ppo_<env>.png (learning curve);
with an --objective other than clip, results/ppo_<env>_<objective>.{json,png}.
PureJaxRL is loaded from PATH at run time (never copied here); it speaks the old 5-value gymnax
step, so it is given rljax's environment through a small adapter injected as its `gymnax.make`.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
import types
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import rljax
from benchmarks import _common
from rljax.algos import ppo
from rljax.core.config import to_dict


# ---------------------------------------------------------------------------------------------
# rljax
# ---------------------------------------------------------------------------------------------


def compile_train(config: ppo.Config, num_seeds: int | None):
    """(compiled program taking keys, compile seconds): one seed or `num_seeds` vmapped."""
    train = lambda key: ppo.train(key, config)  # noqa: E731
    if num_seeds is not None:
        train = jax.vmap(train)
        example = jax.random.split(jax.random.key(0), num_seeds)
    else:
        example = jax.random.key(0)
    compiled, seconds = _common.timed(lambda: jax.jit(train).lower(example).compile())
    return compiled, seconds


def evaluate_seeds(config: ppo.Config, states, num_episodes: int, seed: int) -> np.ndarray:
    """Greedy returns float[seeds, num_episodes] of vmapped trained states."""
    num_seeds = jax.tree.leaves(states.iteration)[0].shape[0]
    keys = jax.random.split(jax.random.key(seed + 10_000), num_seeds)
    fn = jax.jit(jax.vmap(lambda k, s: ppo.evaluate(k, config, s, num_episodes, True)))
    return np.asarray(fn(keys, states))


# ---------------------------------------------------------------------------------------------
# PureJaxRL, loaded from outside the repository
# ---------------------------------------------------------------------------------------------


class OldGymnaxStep:
    """rljax's env behind the pre-1.0 gymnax step: (obs, state, reward, done, info).

    done = terminated or truncated, which is what PureJaxRL was written against.
    """

    def __init__(self, env):
        self._env = env

    def __getattr__(self, name):
        return getattr(self._env, name)

    def reset(self, key, params=None):
        return self._env.reset(key, params)

    def step(self, key, state, action, params=None):
        obs, state, reward, terminated, truncated, _ = self._env.step(key, state, action, params)
        return obs, state, reward, jnp.logical_or(terminated, truncated), {}


def _stub_missing_modules() -> list[str]:
    """Empty stand-ins for PureJaxRL imports its CartPole PPO never uses (brax, navix), and a
    minimal categorical for distrax if it is absent. Returns the names stubbed."""
    stubbed = []

    def absent(name: str) -> bool:
        try:
            return importlib.util.find_spec(name) is None
        except (ImportError, ValueError):
            return True

    if absent("brax"):
        for name in ("brax", "brax.envs", "brax.envs.wrappers", "brax.envs.wrappers.training"):
            sys.modules[name] = types.ModuleType(name)
        sys.modules["brax"].envs = sys.modules["brax.envs"]
        training = sys.modules["brax.envs.wrappers.training"]
        training.EpisodeWrapper = training.AutoResetWrapper = object
        stubbed.append("brax")
    if absent("navix"):
        sys.modules["navix"] = types.ModuleType("navix")
        stubbed.append("navix")
    if absent("distrax"):

        class Categorical:
            def __init__(self, logits):
                self.logits = logits

            def sample(self, seed):
                return jax.random.categorical(seed, self.logits)

            def log_prob(self, value):
                log_probs = jax.nn.log_softmax(self.logits)
                return jnp.take_along_axis(log_probs, value[..., None], axis=-1)[..., 0]

            def entropy(self):
                log_probs = jax.nn.log_softmax(self.logits)
                return -jnp.sum(jnp.exp(log_probs) * log_probs, axis=-1)

        distrax = types.ModuleType("distrax")
        distrax.Categorical = Categorical
        sys.modules["distrax"] = distrax
        stubbed.append("distrax")
    return stubbed


def _load_file(name: str, path: Path) -> types.ModuleType:
    """The module `name` executed from the file `path` (a peer's file, outside the repository)."""
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def load_purejaxrl(path: str):
    """(PureJaxRL's ppo module with the adapter env injected, the stubbed module names)."""
    folder = Path(path)
    if (folder / "purejaxrl" / "ppo.py").exists():
        folder = folder / "purejaxrl"
    if not (folder / "ppo.py").exists():
        raise SystemExit(f"--purejaxrl {path}: no ppo.py there or in its purejaxrl/ folder")
    stubbed = _stub_missing_modules()
    if (folder / "wrappers.py").exists():  # the one sibling ppo.py imports (`from wrappers import`)
        sys.modules["wrappers"] = _load_file("wrappers", folder / "wrappers.py")
    module = _load_file("purejaxrl_ppo", folder / "ppo.py")

    def make(env_id, **kwargs):
        env, env_params = rljax.make(env_id, **kwargs)
        return OldGymnaxStep(env), env_params

    module.gymnax = types.SimpleNamespace(make=make)
    return module, stubbed


def purejaxrl_config(config: ppo.Config) -> dict:
    """The same run in PureJaxRL's dict format."""
    return {
        "LR": config.learning_rate,
        "NUM_ENVS": config.num_envs,
        "NUM_STEPS": config.num_steps,
        "TOTAL_TIMESTEPS": config.total_timesteps,
        "UPDATE_EPOCHS": config.update_epochs,
        "NUM_MINIBATCHES": config.num_minibatches,
        "GAMMA": config.gamma,
        "GAE_LAMBDA": config.gae_lambda,
        "CLIP_EPS": config.clip_eps,
        "ENT_COEF": config.ent_coef,
        "VF_COEF": config.vf_coef,
        "MAX_GRAD_NORM": config.max_grad_norm,
        "ACTIVATION": config.activation,
        "ENV_NAME": config.env_id,
        "ANNEAL_LR": config.anneal_lr,
        "DEBUG": False,
    }


def compile_purejaxrl(module, config: ppo.Config, num_seeds: int | None):
    """(compiled PureJaxRL train taking old-style uint32 keys, compile seconds)."""
    train = module.make_train(purejaxrl_config(config))
    if num_seeds is not None:
        train = jax.vmap(train)
        example = jax.random.split(jax.random.PRNGKey(0), num_seeds)
    else:
        example = jax.random.PRNGKey(0)
    return _common.timed(lambda: jax.jit(train).lower(example).compile())


def purejaxrl_curve(metrics: dict) -> np.ndarray:
    """Mean return of episodes ended per iteration, float[seeds, iterations] (NaN where none)."""
    done = np.asarray(metrics["returned_episode"], bool)  # [S, I, T, N]
    returns = np.asarray(metrics["returned_episode_returns"], np.float64)
    count = done.sum(axis=(2, 3))
    total = np.where(done, returns, 0.0).sum(axis=(2, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)


# ---------------------------------------------------------------------------------------------
# Profile: where one iteration's time goes
# ---------------------------------------------------------------------------------------------


def profile(config: ppo.Config, iterations: int, trace_dir: str | None) -> dict:
    """Seconds per iteration of the rollout+GAE and of the update phase, 1 seed, jitted apart."""
    parts = ppo.make_parts(config)
    state = jax.jit(lambda k: ppo.init(k, config))(jax.random.key(0))

    def collect_only(state):
        def body(state, _):
            rng, key = jax.random.split(state.rng)
            runner, transitions, completed, adv, targets = ppo.collect(
                key, state.params, state.runner, config, parts
            )
            return state.replace(runner=runner, rng=rng), adv.sum()

        return jax.lax.scan(body, state, None, length=iterations)

    def update_only(state, batch):
        def body(learner, key):
            learner, losses = ppo.update(
                key, learner, batch, state.kl_beta, jnp.float32(2.5e-4), config, parts
            )
            return learner, losses["policy_loss"]

        learner = ppo.Learner(state.params, state.opt_state, jnp.ones((), bool))
        return jax.lax.scan(body, learner, jax.random.split(state.rng, iterations))

    def full(state):
        return ppo.run(state, config, iterations)

    _, transitions, _, adv, targets = jax.jit(
        lambda s: ppo.collect(s.rng, s.params, s.runner, config, parts)
    )(state)
    batch = ppo.flatten_batch(transitions, adv, targets)
    out = {}
    for name, fn, args in (
        ("collect_rollout_and_gae", collect_only, (state,)),
        ("update_epochs_minibatches", update_only, (state, batch)),
        ("full_iteration", full, (state,)),
    ):
        compiled, compile_s = _common.timed(lambda: jax.jit(fn).lower(*args).compile())
        compiled(*args)
        _, seconds = _common.timed(lambda: compiled(*args))
        _, seconds2 = _common.timed(lambda: compiled(*args))
        per_iter = min(seconds, seconds2) / iterations
        out[name] = {"seconds_per_iteration": per_iter, "compile_s": compile_s}
        print(f"  {name:28s} {per_iter * 1e3:8.3f} ms/iteration  (compile {compile_s:.1f} s)")
    if trace_dir:
        compiled = jax.jit(full).lower(state).compile()
        with jax.profiler.trace(trace_dir):
            jax.block_until_ready(compiled(state))
        print(f"  profiler trace written to {trace_dir}")
    return out


# ---------------------------------------------------------------------------------------------
# Main
# ---------------------------------------------------------------------------------------------


def plot_curve(path: Path, env_id: str, steps, curves, label, extra=None) -> None:
    """Mean over seeds with a bootstrap 95% band against env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for (x, ys, name, style) in [(steps, curves, label, "-")] + (extra or []):
        ys = np.asarray(ys, np.float64)
        mean = np.nanmean(ys, axis=0)
        lo, hi = _common.bootstrap_band(np.nan_to_num(ys, nan=np.nanmean(ys)))
        ax.plot(x, mean, style, label=name)
        ax.fill_between(x, lo, hi, alpha=0.25)
    ax.set_xlabel("environment steps (per seed)")
    ax.set_ylabel("training episode return")
    ax.set_title(f"PPO on {env_id}: mean and bootstrap 95% CI over {curves.shape[0]} seeds")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.ppo", description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="CartPole-v1", choices=["CartPole-v1", "Acrobot-v1"])
    parser.add_argument("--num-seeds", type=int, default=8)
    parser.add_argument("--total-timesteps", type=int, default=500_000)
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=1, help="timed runs per program (min kept)")
    parser.add_argument("--purejaxrl", default=None, help="path to a PureJaxRL checkout")
    parser.add_argument("--profile", action="store_true", help="only time rollout vs update")
    parser.add_argument("--trace-dir", default=None, help="with --profile: jax.profiler trace")
    parser.add_argument("--out", default=str(_common.RESULTS_DIR))
    parser.add_argument("--objective", default="clip", choices=list(ppo.OBJECTIVES),
                        help="surrogate objective (PureJaxRL, the peer, is clip only)")
    args = parser.parse_args()
    if args.purejaxrl and args.objective != "clip":
        parser.error("--purejaxrl compares the clip objective only; drop it or use --objective clip")

    config = ppo.Config(
        env_id=args.env, total_timesteps=args.total_timesteps, objective=args.objective
    )
    # the clip objective keeps its historical file names; the others get their own
    stem = f"ppo_{args.env}" if args.objective == "clip" else f"ppo_{args.env}_{args.objective}"
    steps_per_seed = config.num_iterations * config.steps_per_iteration
    machine = _common.provenance(args.purejaxrl)
    print(f"PPO {args.env} ({args.objective}): {config.num_iterations} iterations x {config.steps_per_iteration} "
          f"steps = {steps_per_seed} steps per seed; {machine['cpu']}, "
          f"{machine['cores']} cores, load {machine['load_average_before']}, jax {jax.__version__}")

    if args.profile:
        print("profile (1 seed):")
        profile(config, 50, args.trace_dir)
        return

    result: dict = {"env_id": args.env, "objective": args.objective, "config": to_dict(config),
                    "provenance": machine}

    # Throughput and learning: 1 seed, then the 8-seed run whose states are evaluated.
    peers = None
    if args.purejaxrl:
        peers, stubbed = load_purejaxrl(args.purejaxrl)
        result["purejaxrl"] = {"stubbed_modules": stubbed}

    def measure(name, compiled, keys, num_seeds):
        # CPU seconds of this process are reported beside wall seconds: on a shared machine
        # they are far less sensitive to other load than wall time.
        best, best_cpu, out = None, None, None
        for _ in range(args.repeats):
            cpu_start = time.process_time()
            out, seconds = _common.timed(lambda: compiled(keys))
            cpu = time.process_time() - cpu_start
            best = seconds if best is None else min(best, seconds)
            best_cpu = cpu if best_cpu is None else min(best_cpu, cpu)
        rate = num_seeds * steps_per_seed / best
        print(f"  {name:28s} run {best:7.2f} s  {rate:10.0f} env steps/s   "
              f"(cpu {best_cpu:7.2f} s: {num_seeds * steps_per_seed / best_cpu:10.0f} steps/cpu-s)")
        return out, best, rate, best_cpu

    timings = {}
    keys8 = jax.random.split(jax.random.key(args.seed), args.num_seeds)
    programs = [("rljax_1_seed", lambda: compile_train(config, None), jax.random.key(args.seed), 1)]
    if peers:
        programs.append(("purejaxrl_1_seed", lambda: compile_purejaxrl(peers, config, None),
                         jax.random.PRNGKey(args.seed), 1))
    programs.append(("rljax_8_seeds", lambda: compile_train(config, args.num_seeds), keys8,
                     args.num_seeds))
    if peers:
        programs.append(("purejaxrl_8_seeds",
                         lambda: compile_purejaxrl(peers, config, args.num_seeds),
                         jax.random.split(jax.random.PRNGKey(args.seed), args.num_seeds),
                         args.num_seeds))
    outputs = {}
    for name, build, keys, num_seeds in programs:
        compiled, compile_s = build()
        print(f"  {name:28s} compile {compile_s:6.2f} s")
        outputs[name], run_s, rate, cpu_s = measure(name, compiled, keys, num_seeds)
        timings[name] = {"compile_s": compile_s, "run_s": run_s, "env_steps_per_s": rate,
                         "process_cpu_s": cpu_s,
                         "env_steps_per_cpu_s": num_seeds * steps_per_seed / cpu_s,
                         "num_seeds": num_seeds}
        del compiled
    if peers:
        for n in ("1_seed", "8_seeds"):
            ratio = timings[f"rljax_{n}"]["env_steps_per_s"] / timings[f"purejaxrl_{n}"]["env_steps_per_s"]
            cpu_ratio = (timings[f"purejaxrl_{n}"]["process_cpu_s"]
                         / timings[f"rljax_{n}"]["process_cpu_s"])
            timings[f"speed_ratio_rljax_over_purejaxrl_{n}"] = ratio
            timings[f"cpu_time_ratio_purejaxrl_over_rljax_{n}"] = cpu_ratio
            print(f"  rljax / PureJaxRL steps/s ({n}): {ratio:.2f}x wall, {cpu_ratio:.2f}x cpu time")
    result["timing"] = timings

    states, metrics = outputs["rljax_8_seeds"]
    diverged = np.asarray(metrics["diverged"][:, -1])
    returns = evaluate_seeds(config, states, args.eval_episodes, args.seed)  # [S, E]
    per_seed = returns.mean(axis=1)
    summary = _common.summarize(per_seed)
    summary["every_seed_at_least_450"] = bool((per_seed >= 450).all())
    summary["num_seeds_at_500"] = int((per_seed >= 500).sum())
    summary["diverged"] = diverged.tolist()
    summary["eval_episodes_per_seed"] = args.eval_episodes
    summary["per_seed_min_episode"] = returns.min(axis=1).tolist()
    result["greedy_eval"] = summary
    lo, hi = summary["iqm_ci95"]
    print(f"greedy evaluation, {args.eval_episodes} episodes x {args.num_seeds} seeds:")
    print(f"  per seed: {np.round(per_seed, 1).tolist()}")
    print(f"  mean {summary['mean']:.1f}  min {summary['min']:.1f}  max {summary['max']:.1f}  "
          f"IQM {summary['iqm']:.1f} [95% CI {lo:.1f}, {hi:.1f}]  diverged {int(diverged.sum())}")

    env_steps = np.asarray(metrics["env_steps"][0])
    curves = np.asarray(metrics["episode_return"])
    result["training_curve"] = {
        "final_train_return_mean_last10": float(curves[:, -10:].mean()),
    }
    extra = []
    if peers:
        peer_curves = purejaxrl_curve(outputs["purejaxrl_8_seeds"]["metrics"])
        result["purejaxrl"]["final_train_return_mean_last10"] = float(np.nanmean(peer_curves[:, -10:]))
        print(f"  training return, last 10 iterations: rljax {curves[:, -10:].mean():.1f}, "
              f"PureJaxRL {np.nanmean(peer_curves[:, -10:]):.1f}")
        extra.append((env_steps, peer_curves, "PureJaxRL (same config, done = term or trunc)", "--"))

    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    png = out_dir / f"{stem}.png"
    # Before the first episode ends the metric holds its initial 0: leave those points out.
    shown = np.where(np.asarray(metrics["episode_length"]) > 0, curves, np.nan)
    plot_curve(png, args.env, env_steps, shown, f"rljax PPO ({args.objective})", extra)
    _common.finish(result["provenance"])
    json_path = out_dir / f"{stem}.json"
    _common.write_json(json_path, result)
    print(f"wrote {json_path} and {png}")


if __name__ == "__main__":
    main()
