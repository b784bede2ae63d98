#!/usr/bin/env python
"""SAC and TD3 training speed beside rejax 0.1.3, and the floor of their networks' products.

    python -m benchmarks.sac_speed                       # under a Python that has rejax 0.1.3
    python -m benchmarks.sac_speed --repeats 3 --total-timesteps 2000 --total-timesteps-8 600
    python -m benchmarks.sac_speed --no-rejax            # rljax and the floors only

Times, in one process, AOT-compiled (compile seconds reported apart), alternating rounds (every
program once untimed, then once per round in turn), the median and the fastest round, env
steps/s aggregate over seeds, at one matched config: Pendulum-v1 (rljax's, both libraries), 1
env, one gradient step per env step, batch 256, twin [256, 256] critics and a [256, 256] actor
(ReLU), learning rate 3e-4, gamma 0.99, tau 0.005, the same learning_starts and a buffer
holding the whole run; TD3 with policy delay 2, exploration noise 0.1, target noise 0.2 clipped
at 0.5. Programs, 1 seed and 8 vmapped seeds:
- rljax's `sac.train` and `td3.train`;
- rejax's `SAC.train` and `TD3.train` (benchmarks/_rejax.py: its five-value step adapter, the
  config mapping, evaluation removed), on the same rljax env;
- the products alone of each algorithm's gradient steps, as many as the run takes: plain `@`
  products of the networks' shapes and nothing else (no biases, activations, losses, Adam,
  replay or env), per SAC step the actor forward on s', both target critics forward, both
  critics forward and backward, the actor forward on s, both critics forward and their input
  gradients back to the action, the actor backward; per TD3 step the target actor and both
  target critics forward, both critics forward and backward, and on every second step the
  actor forward, the first critic forward and its input gradients, the actor backward. FLOPs
  are counted from the layer sizes (`sac_flops`, `td3_flops`) and checked against XLA's own
  count of one step (`xla_flops_per_step`).
The products' program is a floor under any implementation of the same math on XLA:CPU; each
whole run is also given as its products' GFLOP/s and as its time over the floor's.
Writes results/sac_speed.json.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import _common, _rejax
from rljax.algos import sac, td3
from rljax.core.config import to_dict

ENV_ID = "Pendulum-v1"
OBS, ACT = 3, 1  # Pendulum-v1's observation and action sizes
HIDDEN = (256, 256)
MATCHED = dict(batch_size=256, learning_rate=3e-4, gamma=0.99, tau=0.005)
TD3_NOISE = dict(policy_delay=2, exploration_noise=0.1, target_noise=0.2, target_noise_clip=0.5)
POOL = 64  # distinct batches the products' loop cycles through


def buffer_size(total_timesteps: int) -> int:
    """A buffer holding the whole run, and at least a batch (rljax's rule)."""
    return max(total_timesteps, MATCHED["batch_size"])


def rljax_configs(total_timesteps: int, learning_starts: int) -> dict[str, Any]:
    """{"sac": sac.Config, "td3": td3.Config} at the matched config (module doc)."""
    shared = dict(env_id=ENV_ID, total_timesteps=total_timesteps, learning_starts=learning_starts,
                  buffer_size=buffer_size(total_timesteps), actor_hidden=HIDDEN, critic_hidden=HIDDEN,
                  **MATCHED)
    return {"sac": sac.Config(**shared),
            "td3": td3.Config(**shared, policy_delay=TD3_NOISE["policy_delay"],
                              exploration_noise=TD3_NOISE["exploration_noise"],
                              policy_noise=TD3_NOISE["target_noise"], noise_clip=TD3_NOISE["target_noise_clip"])}


def rejax_kwargs(total_timesteps: int, learning_starts: int) -> dict[str, dict]:
    """{"sac": ..., "td3": ...}: rejax's create arguments at the same config."""
    shared = dict(total_timesteps=total_timesteps, learning_starts=learning_starts, hidden=HIDDEN,
                  buffer_size=buffer_size(total_timesteps), **MATCHED)
    return {"sac": _rejax.sac_kwargs(**shared), "td3": _rejax.td3_kwargs(**shared, **TD3_NOISE)}


# ---------------------------------------------------------------------------------------------
# The products alone
# ---------------------------------------------------------------------------------------------

ACTOR_SAC = (OBS, *HIDDEN, 2 * ACT)  # mean and log-std
ACTOR_TD3 = (OBS, *HIDDEN, ACT)
CRITIC = (OBS + ACT, *HIDDEN, 1)


def products(sizes) -> int:
    """Multiply-adds per row of one forward pass through layers of widths `sizes`."""
    return sum(i * o for i, o in zip(sizes[:-1], sizes[1:]))


def forward_flops(sizes, batch: int) -> int:
    """FLOPs of a forward pass of `batch` rows (2 per multiply-add)."""
    return 2 * batch * products(sizes)


def input_gradient_flops(sizes, batch: int) -> int:
    """FLOPs of the gradients back to the input through every layer (no weight gradients)."""
    return 2 * batch * products(sizes)


def backward_flops(sizes, batch: int) -> int:
    """FLOPs of a backward pass: every weight gradient and the input gradients of all layers
    but the first."""
    return 2 * batch * (2 * products(sizes) - sizes[0] * sizes[1])


def sac_flops(batch: int) -> int:
    """The products of one SAC gradient step (module doc): target actor and critics forward,
    critics forward and backward, the actor's loss through both critics to the action, the
    actor backward."""
    return (forward_flops(ACTOR_SAC, batch) + 2 * forward_flops(CRITIC, batch)
            + 2 * (forward_flops(CRITIC, batch) + backward_flops(CRITIC, batch))
            + forward_flops(ACTOR_SAC, batch) + 2 * forward_flops(CRITIC, batch)
            + 2 * input_gradient_flops(CRITIC, batch) + backward_flops(ACTOR_SAC, batch))


def td3_flops(batch: int, policy_delay: int) -> float:
    """The products of one TD3 gradient step, the actor's share averaged over `policy_delay`."""
    critic_step = (forward_flops(ACTOR_TD3, batch) + 2 * forward_flops(CRITIC, batch)
                   + 2 * (forward_flops(CRITIC, batch) + backward_flops(CRITIC, batch)))
    actor_step = (forward_flops(ACTOR_TD3, batch) + forward_flops(CRITIC, batch)
                  + input_gradient_flops(CRITIC, batch) + backward_flops(ACTOR_TD3, batch))
    return critic_step + actor_step / policy_delay


def _weights(key, sizes):
    keys = jax.random.split(key, len(sizes) - 1)
    return [0.05 * jax.random.normal(k, (i, o)) for k, i, o in zip(keys, sizes[:-1], sizes[1:])]


def _forward(weights, x):
    activations = [x]
    for w in weights:
        activations.append(activations[-1] @ w)
    return activations


def _input_gradient(weights, error):
    for w in reversed(weights):
        error = error @ w.T
    return error


def _backward(weights, activations, error):
    """Weight gradients and the input gradients of all layers but the first."""
    gradients = []
    for layer in reversed(range(len(weights))):
        gradients.append(activations[layer].T @ error)
        if layer > 0:
            error = error @ weights[layer].T
    return gradients[::-1]


def _moved(weights, gradients):
    return [w - 1e-6 * g for w, g in zip(weights, gradients)]


def _critic_step(critics, obs_action, target):
    """Both critics forward and backward toward `target` [B, 1]; the moved weights."""
    moved = []
    for weights in critics:
        activations = _forward(weights, obs_action)
        moved.append(_moved(weights, _backward(weights, activations, activations[-1] - target)))
    return moved


def sac_products_step(carry, batches):
    """One SAC gradient step's products (module doc). carry (actor, critics, target critics),
    each a list of weight matrices; batches: one (obs [B, 3], obs_action [B, 4],
    next_obs_action [B, 4]), whose first 3 columns of next_obs_action are s'."""
    actor, critics, targets = carry
    (obs, obs_action, next_obs_action), = batches
    next_actions = _forward(actor, next_obs_action[:, :OBS])[-1]
    target = sum(_forward(w, next_obs_action)[-1] for w in targets) + next_actions[:, :1]
    critics = _critic_step(critics, obs_action, target)
    activations = _forward(actor, obs)
    action_error = sum(_input_gradient(w, _forward(w, obs_action)[-1])[:, OBS:] for w in critics)
    error = jnp.concatenate([action_error, activations[-1][:, ACT:]], axis=1)
    actor = _moved(actor, _backward(actor, activations, error))
    return (actor, critics, targets), None


def td3_products_steps(carry, batches):
    """`len(batches)` (the policy delay) TD3 gradient steps' products, one batch each: every
    step the critics', the last also the actor's through the first critic (module doc)."""
    actor, critics, targets, target_actor = carry
    for obs, obs_action, next_obs_action in batches:
        next_action = _forward(target_actor, next_obs_action[:, :OBS])[-1]
        target = sum(_forward(w, next_obs_action)[-1] for w in targets) + next_action
        critics = _critic_step(critics, obs_action, target)
    activations = _forward(actor, obs)
    error = _input_gradient(critics[0], _forward(critics[0], obs_action)[-1])[:, OBS:]
    actor = _moved(actor, _backward(actor, activations, error))
    return (actor, critics, targets, target_actor), None


def _pool(key, batch: int):
    keys = jax.random.split(key, 3)
    return (jax.random.normal(keys[0], (POOL, batch, OBS)),
            jax.random.normal(keys[1], (POOL, batch, OBS + ACT)),
            jax.random.normal(keys[2], (POOL, batch, OBS + ACT)))


def _initial(key, algorithm: str):
    keys = jax.random.split(key, 6)
    actor = _weights(keys[0], ACTOR_SAC if algorithm == "sac" else ACTOR_TD3)
    critics = [_weights(keys[1], CRITIC), _weights(keys[2], CRITIC)]
    targets = [_weights(keys[3], CRITIC), _weights(keys[4], CRITIC)]
    if algorithm == "sac":
        return actor, critics, targets
    return actor, critics, targets, _weights(keys[5], ACTOR_TD3)


def _group(algorithm: str, policy_delay: int) -> int:
    """Gradient steps per step of the products' loop: 1 (SAC), policy_delay (TD3)."""
    return 1 if algorithm == "sac" else policy_delay


def _step_function(algorithm: str):
    return sac_products_step if algorithm == "sac" else td3_products_steps


def _batches(pool, index, group: int):
    """The loop step `index`'s `group` batches, each its own pool entry (so that no product is
    shared between the gradient steps of one loop step, which XLA would compute once)."""
    return [jax.tree.map(lambda x: x[(index * group + j) % POOL], pool) for j in range(group)]


def products_only(algorithm: str, gradient_steps: int, batch: int, policy_delay: int = 2):
    """train(key) -> a scalar: `gradient_steps` of `algorithm`'s products alone (TD3: in groups
    of `policy_delay`), over batches from a fixed pool (the index changes every step, so nothing
    is hoisted out of the loop)."""
    group = _group(algorithm, policy_delay)
    step = _step_function(algorithm)

    def train(key):
        init_key, pool_key = jax.random.split(key)
        pool = _pool(pool_key, batch)

        def body(carry, index):
            return step(carry, _batches(pool, index, group))

        carry, _ = jax.lax.scan(body, _initial(init_key, algorithm), jnp.arange(gradient_steps // group))
        return sum(jnp.sum(w) for w in jax.tree.leaves(carry))

    return train


def xla_flops_per_step(algorithm: str, batch: int, policy_delay: int = 2) -> float:
    """XLA's own FLOP count of one step of the products' loop, its batches taken from the pool
    inside the program as the loop takes them (TD3: per gradient step, its group of
    `policy_delay` divided by it)."""
    group, step = _group(algorithm, policy_delay), _step_function(algorithm)
    carry = _initial(jax.random.key(0), algorithm)

    def loop_step(carry, pool, index):  # as the products' scan runs it: batches taken inside
        return step(carry, _batches(pool, index, group))

    analysis = jax.jit(loop_step).lower(carry, _pool(jax.random.key(1), batch), 0).compile().cost_analysis()
    analysis = analysis[0] if isinstance(analysis, (list, tuple)) else analysis
    return float(analysis["flops"]) / group


# ---------------------------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------------------------


def seed_keys(seeds: int):
    return jax.random.key(0) if seeds == 1 else jax.random.split(jax.random.key(0), seeds)


def functions_for(timesteps: int, learning_starts: int, with_rejax: bool) -> dict[str, tuple]:
    """name -> train(key) of every program at `timesteps` env steps per seed."""
    import rljax

    configs = rljax_configs(timesteps, learning_starts)
    gradient_steps = timesteps - learning_starts
    functions = {
        "rljax_sac": lambda key: sac.train(key, configs["sac"]),
        "rljax_td3": lambda key: td3.train(key, configs["td3"]),
        "products_sac": products_only("sac", gradient_steps, MATCHED["batch_size"]),
        "products_td3": products_only("td3", gradient_steps, MATCHED["batch_size"],
                                      TD3_NOISE["policy_delay"]),
    }
    if with_rejax:
        env, params = rljax.make(ENV_ID)
        kwargs = rejax_kwargs(timesteps, learning_starts)
        functions["rejax_sac"] = _rejax.make_train("sac", env, params, kwargs["sac"])
        functions["rejax_td3"] = _rejax.make_train("td3", env, params, kwargs["td3"])
    order = ("rljax_sac", "rejax_sac", "products_sac", "rljax_td3", "rejax_td3", "products_td3")
    return {name: functions[name] for name in order if name in functions}


def compile_all(functions: dict, seeds: int, programs: dict, seeds_of: dict,
                threads: int = 1) -> dict[str, float]:
    """`_common.compile_for_seeds` of each program, `threads` at a time (XLA's compile releases
    the GIL); name -> its trace + compile seconds (inflated where several compile together)."""
    from concurrent.futures import ThreadPoolExecutor

    def one(name):
        start = time.perf_counter()
        _common.compile_for_seeds({name: (functions[name], seed_keys(seeds))}, seeds, programs, seeds_of)
        seconds = time.perf_counter() - start
        print(f"  {name}_{seeds:<3d} compile {seconds:6.1f} s", flush=True)
        return f"{name}_{seeds}", seconds

    with ThreadPoolExecutor(max_workers=threads) as pool:
        seconds = dict(pool.map(one, list(functions)))
    # the rounds run the programs in this order, whatever order they compiled in
    order = [f"{name}_{seeds}" for name in functions]
    for name in order:
        programs[name] = programs.pop(name)
    return {name: seconds[name] for name in order}


def rows_for(walls: dict, seeds_of: dict, env_steps: dict, flops: dict, compile_s: dict) -> dict:
    """Per program: rounds, median, fastest, env steps/s at both, its products' GFLOP/s."""
    rows = {}
    for name, rounds in walls.items():
        algorithm, seeds = name.rsplit("_", 2)[1], seeds_of[name]
        steps, total_flops = env_steps[seeds], flops[algorithm][seeds]
        median, fastest = float(np.median(rounds)), float(min(rounds))
        rows[name] = {"seeds": seeds, "compile_s": compile_s[name], "run_s": rounds,
                      "median_run_s": median, "fastest_run_s": fastest,
                      "env_steps_per_s": seeds * steps / median,
                      "env_steps_per_s_fastest": seeds * steps / fastest,
                      "products_gflop_per_s": seeds * total_flops / median / 1e9}
    return rows


def comparisons(rows: dict, seed_counts, with_rejax: bool) -> dict:
    """Per algorithm and seed count: rljax's speed over rejax's, and each run's time over the
    products' floor, at the medians and at the fastest rounds."""
    out = {}
    for algorithm in ("sac", "td3"):
        for seeds in seed_counts:
            ours, floor = rows[f"rljax_{algorithm}_{seeds}"], rows[f"products_{algorithm}_{seeds}"]
            entry = {"rljax_over_floor": ours["median_run_s"] / floor["median_run_s"],
                     "rljax_over_floor_fastest": ours["fastest_run_s"] / floor["fastest_run_s"]}
            if with_rejax:
                theirs = rows[f"rejax_{algorithm}_{seeds}"]
                entry.update({
                    "rljax_speed_over_rejax": theirs["median_run_s"] / ours["median_run_s"],
                    "rljax_speed_over_rejax_fastest": theirs["fastest_run_s"] / ours["fastest_run_s"],
                    "rejax_over_floor": theirs["median_run_s"] / floor["median_run_s"],
                    "rejax_over_floor_fastest": theirs["fastest_run_s"] / floor["fastest_run_s"]})
            out[f"{algorithm}_{seeds}"] = entry
    return out


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.sac_speed", description=__doc__.splitlines()[1])
    parser.add_argument("--total-timesteps", type=int, default=1500, help="env steps per seed, 1 seed")
    parser.add_argument("--total-timesteps-8", type=int, default=500,
                        help="env steps per seed of the 8-seed programs (the host's time is short)")
    parser.add_argument("--learning-starts", type=int, default=100,
                        help="env steps before the first gradient step (both libraries)")
    parser.add_argument("--repeats", type=int, default=2, help="timed rounds after the untimed one")
    parser.add_argument("--compile-threads", type=int, default=1,
                        help="programs compiled at a time (their compile seconds then overlap)")
    parser.add_argument("--no-rejax", action="store_true", help="leave rejax out (not installed)")
    parser.add_argument("--out", default=str(_common.RESULTS_DIR / "sac_speed.json"))
    args = parser.parse_args()

    with_rejax = not args.no_rejax
    timesteps = {1: args.total_timesteps, 8: args.total_timesteps_8}
    block = _common.provenance()
    batch = MATCHED["batch_size"]
    flops_per_step = {"sac": sac_flops(batch), "td3": td3_flops(batch, TD3_NOISE["policy_delay"])}
    xla_flops = {a: xla_flops_per_step(a, batch, TD3_NOISE["policy_delay"]) for a in ("sac", "td3")}
    programs, seeds_of, compile_s = {}, {}, {}
    for seeds, steps in timesteps.items():
        compile_s.update(compile_all(functions_for(steps, args.learning_starts, with_rejax), seeds,
                                     programs, seeds_of, args.compile_threads))
    walls = _common.time_rounds(programs, args.repeats)
    gradient_steps = {s: t - args.learning_starts for s, t in timesteps.items()}
    flops = {a: {s: gradient_steps[s] * f for s in timesteps} for a, f in flops_per_step.items()}
    rows = rows_for(walls, seeds_of, timesteps, flops, compile_s)
    result = {
        "env_id": ENV_ID,
        "matched": {**MATCHED, "hidden": HIDDEN, "num_envs": 1, "gradient_steps_per_env_step": 1,
                    "learning_starts": args.learning_starts, "td3": TD3_NOISE},
        "configs": {name: to_dict(c) for name, c in rljax_configs(args.total_timesteps,
                                                                  args.learning_starts).items()},
        "env_steps_per_seed": {str(s): t for s, t in timesteps.items()},
        "gradient_steps_per_seed": {str(s): g for s, g in gradient_steps.items()},
        "products_flops_per_gradient_step": flops_per_step,
        "xla_flops_per_gradient_step": xla_flops,
        "rounds": args.repeats,
        "compile_threads": args.compile_threads,
        "rejax_version": _rejax.version() if with_rejax else None,
        "settings": {"xla_flags": os.environ.get("XLA_FLAGS", ""), "cpu_devices": jax.local_device_count(),
                     "cpu_affinity": _common.usable_cores()},
        "programs": rows,
        "comparisons": comparisons(rows, timesteps, with_rejax),
        "provenance": _common.finish(block),
    }
    for name, row in rows.items():
        print(f"{name:18s} median {row['median_run_s']:7.2f} s (fastest {row['fastest_run_s']:7.2f})  "
              f"{row['env_steps_per_s']:8.0f} env steps/s  products at {row['products_gflop_per_s']:5.1f} GFLOP/s")
    for name, entry in result["comparisons"].items():
        print(name, {k: round(v, 3) for k, v in entry.items()})
    _common.write_json(Path(args.out), result)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
