"""PQN's speed: env steps/s beside purejaxql's and rejax's PQN at matched configs, and the time
to a solved CartPole-v1 for the PQN, DQN and PPO presets.

    python -m benchmarks.pqn_speed --purejaxql /path/to/purejaxql      # side by side (+ rejax)
    python -m benchmarks.pqn_speed --part solve                          # time to solve

Side by side (`--part speed`): in one process, each program compiled ahead, then `--rounds`
alternating rounds (every program once per round, `benchmarks._common.time_rounds`), 1 seed
and `--seeds` vmapped, on CartPole-v1 (rljax's environment for all three, behind the old
five-value gymnax step for the peers). Pairs:
- purejaxql's `purejaxql/pqn_gymnax.py` (commit 47af6d7, loaded unmodified from `--purejaxql`,
  a folder outside this repository) at its CartPole config against `pqn.Config()` at the same
  budget. Its in-training test (TEST_DURING_TRAINING) and wandb are off: rljax's run has no
  in-training evaluation either. Its module imports hydra, omegaconf, safetensors.flax and
  wandb at top level for its command line, sweeps and saving only: where absent they are
  stubbed with empty modules in `sys.modules` (recorded under "stubbed").
  Its `FlattenObservationWrapper` and `LogWrapper` names are the old five-value wrappers
  written below (gymnax 1.x's are six-value); CartPole's observations are flat already.
- rejax 0.1.3's `PQN` (imported from the running Python; its network is 64-64 with LayerNorm,
  fixed in `create_agent`) against `pqn.Config(hidden_sizes=(64, 64))`, same envs, steps,
  epochs and minibatches; its evaluation callback is replaced by one that does nothing (set on
  the created object, rejax's code unchanged), so both time training only.

The floor (as benchmarks/ppo_roofline.py's): `products_only` runs the default network's matrix
products alone for as many iterations (`products_only`), in the same rounds;
"speedup" gives each peer's run time over rljax's and over the floor's (the most any program
whose time includes those products could beat the peer by).

Time to solve (`--part solve`): for `ALGO.tuned("CartPole-v1")` of PQN, DQN and PPO, the wall
time of compiling and running `--seeds` vmapped seeds plus a greedy evaluation of 100 episodes
per seed, and whether every seed's mean is >= 475; where a seed falls short, the preset again at
2x and then 4x its budget (`SOLVE_BUDGETS`), and the time to solve is the first solving
attempt's wall time.

Writes results/pqn_speed.json (parts kept across calls), with provenance.
"""

from __future__ import annotations

import argparse
import dataclasses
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
from rljax.algos import dqn, ppo, pqn
from rljax.core.config import to_dict

OUT = _common.RESULTS_DIR / "pqn_speed.json"
PUREJAXQL_COMMIT = "47af6d7b35c89ddfe633aaf7341bdb8964cb7cce"
PUREJAXQL_REPOSITORY = "github.com/mttga/purejaxql"


# ---------------------------------------------------------------------------------------------
# The old gymnax interface the peers were written against
# ---------------------------------------------------------------------------------------------


class _Wrapper:
    """Forwards every attribute it lacks to the env inside (deep-copyable: rejax copies it)."""

    def __init__(self, env):
        self._env = env

    def __getattr__(self, name):
        if name == "_env":  # not set yet (copy.deepcopy builds the object bare)
            raise AttributeError(name)
        return getattr(self._env, name)


class OldGymnaxStep(_Wrapper):
    """rljax's env behind the pre-1.0 gymnax step: (obs, state, reward, done, info), done =
    terminated or truncated, which is what purejaxql and rejax 0.1.3 unpack."""


    def reset(self, key, params=None):
        return self._env.reset(key, params)

    def step(self, key, state, action, params=None):
        obs, state, reward, terminated, truncated, _ = self._env.step(key, state, action, params)
        return obs, state, reward, jnp.logical_or(terminated, truncated), {}


class OldFlatten(_Wrapper):
    """The old `FlattenObservationWrapper` for flat observations: the env as it is."""



@jax.tree_util.register_dataclass
@dataclasses.dataclass
class LogState:
    env_state: object
    episode_returns: jax.Array
    episode_lengths: jax.Array
    returned_episode_returns: jax.Array
    returned_episode_lengths: jax.Array
    timestep: jax.Array


class OldLog(_Wrapper):
    """The old five-value `LogWrapper`: episode returns and lengths in `info`."""


    def reset(self, key, params=None):
        obs, env_state = self._env.reset(key, params)
        zero = jnp.zeros((), jnp.float32)
        return obs, LogState(env_state, zero, jnp.zeros((), jnp.int32), zero, jnp.zeros((), jnp.int32),
                             jnp.zeros((), jnp.int32))

    def step(self, key, state, action, params=None):
        obs, env_state, reward, done, info = self._env.step(key, state.env_state, action, params)
        returns = state.episode_returns + reward
        lengths = state.episode_lengths + 1
        state = LogState(
            env_state, jnp.where(done, 0.0, returns), jnp.where(done, 0, lengths),
            jnp.where(done, returns, state.returned_episode_returns),
            jnp.where(done, lengths, state.returned_episode_lengths), state.timestep + 1)
        info = {**info, "returned_episode_returns": state.returned_episode_returns,
                "returned_episode_lengths": state.returned_episode_lengths,
                "timestep": state.timestep, "returned_episode": done}
        return obs, state, reward, done, info


def make_old_env(env_id):
    """(rljax's env behind the old step, its params): the peers' `gymnax.make`."""
    env, env_params = rljax.make(env_id)
    return OldGymnaxStep(env), env_params


# ---------------------------------------------------------------------------------------------
# The peers
# ---------------------------------------------------------------------------------------------


def stub_unused_imports() -> list[str]:
    """Empty modules for what purejaxql imports at top level but never uses in `make_train`
    (its CLI, sweeps and saving), where they are not installed. Returns the names stubbed."""
    stubbed = []
    for name in ("hydra", "omegaconf", "safetensors", "safetensors.flax", "wandb"):
        try:
            present = importlib.util.find_spec(name) is not None
        except (ImportError, ValueError):
            present = False
        if not present:
            sys.modules[name] = types.ModuleType(name)
            stubbed.append(name)
    if "hydra" in stubbed:  # `@hydra.main(...)` decorates its command-line entry at import
        sys.modules["hydra"].main = lambda **_: (lambda function: function)
    sys.modules["omegaconf"].OmegaConf = getattr(sys.modules["omegaconf"], "OmegaConf", None)
    flax_module = sys.modules["safetensors.flax"]
    flax_module.load_file = getattr(flax_module, "load_file", None)
    flax_module.save_file = getattr(flax_module, "save_file", None)
    return stubbed


def load_purejaxql(folder: str):
    """(purejaxql's pqn_gymnax module with the old-step env injected, the stubbed names)."""
    path = Path(folder) / "purejaxql" / "pqn_gymnax.py"
    if not path.exists():
        raise SystemExit(f"--purejaxql {folder}: no purejaxql/pqn_gymnax.py there")
    stubbed = stub_unused_imports()
    spec = importlib.util.spec_from_file_location("purejaxql_pqn_gymnax", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.gymnax = types.SimpleNamespace(make=make_old_env)
    module.FlattenObservationWrapper, module.LogWrapper = OldFlatten, OldLog
    return module, stubbed


def purejaxql_config(config: pqn.Config) -> dict:
    """`config` in purejaxql's dict (its pqn_cartpole.yaml keys), no in-training test, no wandb."""
    return {
        "TOTAL_TIMESTEPS": config.total_timesteps, "TOTAL_TIMESTEPS_DECAY": config.total_timesteps,
        "NUM_ENVS": config.num_envs, "NUM_STEPS": config.num_steps,
        "EPS_START": config.epsilon_start, "EPS_FINISH": config.epsilon_end,
        "EPS_DECAY": config.epsilon_decay_fraction, "NUM_MINIBATCHES": config.num_minibatches,
        "NUM_EPOCHS": config.update_epochs, "NORM_INPUT": False,
        "HIDDEN_SIZE": config.hidden_sizes[0], "NUM_LAYERS": len(config.hidden_sizes),
        "NORM_TYPE": "layer_norm" if config.layer_norm else "none", "LR": config.learning_rate,
        "MAX_GRAD_NORM": config.max_grad_norm, "LR_LINEAR_DECAY": config.anneal_lr,
        "REW_SCALE": config.reward_scale, "GAMMA": config.gamma, "LAMBDA": config.q_lambda,
        "ENV_NAME": config.env_id, "ENV_KWARGS": {}, "TEST_DURING_TRAINING": False,
        "WANDB_MODE": "disabled",
    }


def rejax_train(config: pqn.Config):
    """rejax 0.1.3's PQN on the same env, envs, steps, epochs, minibatches and budget: a
    function of one key, training only."""
    from rejax import PQN

    env, env_params = make_old_env(config.env_id)
    algo = PQN.create(
        env=env, env_params=env_params, num_envs=config.num_envs, num_steps=config.num_steps,
        num_epochs=config.update_epochs, num_minibatches=config.num_minibatches,
        total_timesteps=config.total_timesteps, learning_rate=config.learning_rate,
        max_grad_norm=config.max_grad_norm, gamma=config.gamma, td_lambda=config.q_lambda,
        eps_start=config.epsilon_start, eps_end=config.epsilon_end,
        exploration_fraction=config.epsilon_decay_fraction, eval_freq=config.total_timesteps,
        skip_initial_evaluation=True,
    )
    algo = algo.replace(eval_callback=lambda algo, ts, rng: ())
    return lambda key: algo.train(key)[0]


# ---------------------------------------------------------------------------------------------
# The floor: the network's products alone (as benchmarks/ppo_roofline.py builds PPO's)
# ---------------------------------------------------------------------------------------------


def iteration_flops(config: pqn.Config, obs_size: int = 4, num_actions: int = 2) -> int:
    """Floating-point operations of one iteration's matrix products (2 per multiply-add): the
    rollout's forwards on num_envs x num_steps observations, then update_epochs x
    num_minibatches forward and backward passes on minibatch_size rows."""
    sizes = (obs_size, *config.hidden_sizes, num_actions)
    return (_common.products_flops(sizes, config.num_envs * config.num_steps, backward=False)
            + config.update_epochs * config.num_minibatches
            * _common.products_flops(sizes, config.minibatch_size))


def products_only(config: pqn.Config, obs_size: int = 4, num_actions: int = 2):
    """train(key) -> a scalar: `config.num_iterations` iterations of PQN's products alone: the
    rollout's forwards one step after the other (each step's input depending on the last
    step's output, as a rollout's does), then every epoch's and minibatch's forward and backward
    on a minibatch of the rollout's inputs; plain `@` of the same shapes and nothing else (no
    biases, LayerNorm, activations, env, epsilon, targets, loss, clip or RAdam)."""
    sizes = (obs_size, *config.hidden_sizes, num_actions)
    envs, steps, minibatch = config.num_envs, config.num_steps, config.minibatch_size

    def train(key):
        keys = iter(jax.random.split(key, len(sizes) + 1))
        weights = [0.1 * jax.random.normal(next(keys), (i, o)) for i, o in zip(sizes[:-1], sizes[1:])]
        observations = jax.random.normal(next(keys), (steps, envs, obs_size))

        def iteration(weights, _):
            def rollout_step(previous, obs):
                x = obs + 1e-6 * previous
                q = x
                for w in weights:
                    q = q @ w
                return jnp.sum(q, axis=-1, keepdims=True), x

            _, inputs = jax.lax.scan(rollout_step, jnp.zeros((envs, 1)), observations)
            batch = inputs.reshape(steps * envs, -1)

            def minibatch_step(weights, index):
                x = jax.lax.dynamic_slice_in_dim(batch, index * minibatch, minibatch)
                return _common.plain_products_step(weights, x)[0], None

            indices = jnp.arange(config.update_epochs * config.num_minibatches) % config.num_minibatches
            weights, _ = jax.lax.scan(minibatch_step, weights, indices)
            return weights, None

        weights, _ = jax.lax.scan(iteration, weights, None, length=config.num_iterations)
        return sum(jnp.sum(w) for w in weights)

    return train


# ---------------------------------------------------------------------------------------------
# Parts
# ---------------------------------------------------------------------------------------------


def speed(args) -> dict:
    config = pqn.Config(total_timesteps=args.total_timesteps)
    small = dataclasses.replace(config, hidden_sizes=(64, 64))
    functions = {"rljax": (lambda key: pqn.train(key, config)[0].params, "new"),
                 "rljax_64": (lambda key: pqn.train(key, small)[0].params, "new"),
                 "products_only": (products_only(config), "new")}
    stubbed = []
    if args.purejaxql:
        module, stubbed = load_purejaxql(args.purejaxql)
        train = module.make_train(purejaxql_config(config))
        functions["purejaxql"] = (lambda key: train(key)["runner_state"][0].params, "old")
    if not args.no_rejax:
        functions["rejax_64"] = (rejax_train(small), "new")
    programs, seeds_of, compile_s = {}, {}, {}
    for seeds in (1, args.seeds):
        for name, (function, key_kind) in functions.items():
            key = jax.random.key(0) if key_kind == "new" else jax.random.PRNGKey(0)
            argument = key if seeds == 1 else (jax.random.split(key, seeds))
            start = time.perf_counter()
            _common.compile_for_seeds({name: (function, argument)}, seeds, programs, seeds_of)
            compile_s[f"{name}_{seeds}"] = time.perf_counter() - start
            print(f"compiled {name}_{seeds} in {compile_s[f'{name}_{seeds}']:.1f} s", flush=True)
    walls = _common.time_rounds(programs, args.rounds)
    steps = config.num_iterations * config.steps_per_iteration
    rows = {}
    for name, rounds in walls.items():
        median = float(np.median(rounds))
        rows[name] = {"seeds": seeds_of[name], "run_s": rounds, "median_run_s": median,
                      "compile_s": compile_s[name],
                      "env_steps_per_s": seeds_of[name] * steps / median}
        flops = iteration_flops(small if name.rpartition("_")[0].endswith("64") else config)
        rows[name]["products_gflop_per_s"] = seeds_of[name] * config.num_iterations * flops / median / 1e9
        print(f"{name:16s} median {median:7.2f} s  {rows[name]['env_steps_per_s']:10,.0f} env steps/s",
              flush=True)
    ratios = {}
    for seeds in (1, args.seeds):
        for ours, peer in (("rljax", "purejaxql"), ("rljax_64", "rejax_64"),
                           ("products_only", "purejaxql"), ("products_only", "rljax")):
            if f"{peer}_{seeds}" in rows:
                ratios[f"{ours}_over_{peer}_{seeds}"] = (
                    rows[f"{peer}_{seeds}"]["median_run_s"] / rows[f"{ours}_{seeds}"]["median_run_s"])
    print({k: round(v, 2) for k, v in ratios.items()})
    return {"config": to_dict(config), "config_64": to_dict(small), "env_steps_per_seed": steps,
            "rounds": args.rounds, "rows": rows, "speedup": ratios, "stubbed": stubbed,
            "purejaxql_commit": PUREJAXQL_COMMIT if args.purejaxql else None}


SOLVE_BUDGETS = (1, 2, 4)  # multiples of a preset's budget tried until every seed solves


def solve_attempt(module, config, seeds: int) -> dict:
    """Compile, train `seeds` vmapped seeds of `config` and evaluate each greedily over 100
    episodes, all in one program; its wall time (compile included) and per-seed means."""
    keys = jax.random.split(jax.random.key(0), seeds)

    def train_and_evaluate(keys):
        states, _ = jax.vmap(module.train, in_axes=(0, None))(keys, config)
        eval_keys = jax.vmap(lambda k: jax.random.fold_in(k, 1))(keys)
        return jax.vmap(lambda k, s: module.evaluate(k, config, s, 100))(eval_keys, states)

    start = time.perf_counter()
    compiled = jax.jit(train_and_evaluate).lower(keys).compile()
    compile_s = time.perf_counter() - start
    returns = np.asarray(jax.block_until_ready(compiled(keys)))
    wall_s = time.perf_counter() - start
    per_seed = returns.mean(axis=-1)
    return {"total_timesteps": config.total_timesteps, "compile_s": compile_s,
            "wall_s_compile_included": wall_s, "per_seed_mean_eval": per_seed.tolist(),
            "min": float(per_seed.min()), "solved_every_seed": bool((per_seed >= 475).all())}


def solve(args) -> dict:
    """Per algorithm: its preset, then (where a seed stays below 475) the preset at twice and
    four times its budget, until every seed solves; the time to solve is the wall time of the
    first attempt that solves (the failed attempts before it are listed, not added)."""
    rows = {}
    for name, module in (("pqn", pqn), ("dqn", dqn), ("ppo", ppo)):
        preset = module.tuned("CartPole-v1")
        attempts = []
        for multiple in SOLVE_BUDGETS:
            config = dataclasses.replace(preset, total_timesteps=preset.total_timesteps * multiple)
            attempt = solve_attempt(module, config, args.seeds)
            attempts.append({"budget_multiple": multiple, **attempt})
            print(f"{name} x{multiple}: {attempt['wall_s_compile_included']:7.1f} s (compile "
                  f"{attempt['compile_s']:.1f} s), worst seed {attempt['min']:.1f}, solved "
                  f"{attempt['solved_every_seed']}", flush=True)
            if attempt["solved_every_seed"]:
                break
        solved = attempts[-1]["solved_every_seed"]
        rows[name] = {"config": to_dict(preset), "attempts": attempts, "solved": solved,
                      "time_to_solve_s": attempts[-1]["wall_s_compile_included"] if solved else None}
    if rows["pqn"]["solved"] and rows["dqn"]["solved"]:
        rows["dqn_over_pqn"] = rows["dqn"]["time_to_solve_s"] / rows["pqn"]["time_to_solve_s"]
    rows["seeds"] = args.seeds
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.pqn_speed",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=("speed", "solve"), default="speed")
    parser.add_argument("--purejaxql", default=None, help="a folder holding purejaxql at 47af6d7")
    parser.add_argument("--no-rejax", action="store_true", help="leave rejax out")
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--total-timesteps", type=int, default=131_072)
    args = parser.parse_args()
    peers = {} if not args.purejaxql else {"purejaxql": (args.purejaxql, PUREJAXQL_REPOSITORY)}
    block = _common.records.provenance(peers=peers)
    result = speed(args) if args.part == "speed" else solve(args)
    result["provenance"] = _common.finish(block)
    payload = _common.read_results(OUT)
    payload[args.part] = result
    payload["provenance"] = result["provenance"]
    _common.write_json(OUT, payload)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
