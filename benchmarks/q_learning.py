"""Tabular Q-learning on slippery FrozenLake 4x4 and 8x8: success of the learned greedy policy
against the optimal policy's, over seeds trained as one vmapped program per map.

    python -m benchmarks.q_learning            # 8 seeds, writes results/q_learning.json

For each seed it reports the greedy policy's exact probability of reaching the goal within the
step limit (finite-horizon evaluation on the transition table) and its empirical success rate
over evaluation episodes. The references are the greedy policy of Q* (value iteration, the same
gamma: the optimal policy of the discounted problem Q-learning solves) and the best success
probability any policy can reach within the step limit (finite-horizon optimum; Gymnasium
documents it as 0.74 for 4x4 and 0.91 for 8x8).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from rljax.algos import q_learning as ql
from rljax.core.config import to_dict
from rljax.tools import machine

CONFIGS = {
    "4x4": ql.Config(map_name="4x4", total_timesteps=400_000),
    "8x8": ql.Config(
        map_name="8x8", total_timesteps=3_000_000, learning_rate=0.2, final_learning_rate=0.02
    ),
}


def discounted_policy_value(params, policy: np.ndarray, gamma: float) -> np.ndarray:
    """float64[S]: V^pi = (I - gamma P_pi)^-1 R_pi for a deterministic policy, from the table."""
    probs = np.asarray(params.transition_probs, np.float64)
    next_state = np.asarray(params.transition_next_state)
    reward = np.asarray(params.transition_reward, np.float64)
    continues = ~np.asarray(params.transition_terminal)
    num_states = probs.shape[0]
    states = np.arange(num_states)
    p, s_next = probs[states, policy], next_state[states, policy]  # [S, K]
    p_pi = np.zeros((num_states, num_states))
    np.add.at(p_pi, (states[:, None].repeat(p.shape[1], 1), s_next), p * continues[states, policy])
    r_pi = np.sum(p * reward[states, policy], axis=-1)
    return np.linalg.solve(np.eye(num_states) - gamma * p_pi, r_pi)


def benchmark_map(config: ql.Config, num_seeds: int, num_episodes: int, seed: int) -> dict:
    """Train `num_seeds` runs as one vmapped program; evaluate each and the references."""
    _, params = ql.make_env(config)
    keys = jax.random.split(jax.random.key(seed), num_seeds)
    sweep = jax.jit(jax.vmap(ql.train, in_axes=(0, None)), static_argnums=1)

    start = time.perf_counter()
    compiled = sweep.lower(keys, config).compile()
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    states, metrics = jax.block_until_ready(compiled(keys))
    train_s = time.perf_counter() - start

    q_star = ql.value_iteration(params, config.gamma)
    v_star = jnp.max(q_star, axis=-1)
    policies = jax.vmap(ql.greedy_policy)(states.q_table)  # [seeds, S]
    exact = jax.vmap(lambda pi: ql.policy_success_probability(params, pi)[0])(policies)
    # A greedy action is optimal where it maximises Q* (up to float32 rounding).
    q_of_greedy = jnp.take_along_axis(q_star[None], policies[..., None], axis=-1)[..., 0]
    optimal_everywhere = jnp.all(q_of_greedy >= v_star[None] - 1e-6, axis=-1)
    q_error = jnp.max(jnp.abs(states.q_table - q_star[None]), axis=(1, 2))
    tiles = np.asarray(params.desc).ravel()
    playable = (tiles != 2) & (tiles != 3)  # not a hole or the goal
    greedy_is_optimal = np.asarray(q_of_greedy >= v_star[None] - 1e-6)
    optimal_fraction = greedy_is_optimal[:, playable].mean(axis=-1)
    value_start = [
        discounted_policy_value(params, np.asarray(pi), config.gamma)[0] for pi in policies
    ]

    eval_keys = jax.random.split(jax.random.key(seed + 1), num_seeds)
    evaluate = jax.jit(
        jax.vmap(lambda k, s: ql.evaluate(k, config, s, num_episodes))
    )
    empirical = evaluate(eval_keys, states).mean(axis=-1)
    star_state = jax.tree.map(lambda x: x[0], states).replace(q_table=q_star)
    star_empirical = ql.evaluate(jax.random.key(seed + 2), config, star_state, num_episodes).mean()

    star_exact = ql.policy_success_probability(params, ql.greedy_policy(q_star))[0]
    horizon_optimum = ql.optimal_success_probability(params)[0]
    return {
        "config": to_dict(config),
        "num_seeds": num_seeds,
        "num_eval_episodes": num_episodes,
        "env_steps_per_seed": int(metrics["env_steps"][0, -1]),
        "learned_success_exact": np.asarray(exact).tolist(),
        "learned_success_empirical": np.asarray(empirical).tolist(),
        "learned_policy_optimal": np.asarray(optimal_everywhere).tolist(),
        "learned_q_max_abs_error": np.asarray(q_error).tolist(),
        "learned_optimal_action_fraction": np.asarray(optimal_fraction).tolist(),
        "learned_discounted_value_start": [float(v) for v in value_start],
        "optimal_policy_success_exact": float(star_exact),
        "optimal_policy_success_empirical": float(star_empirical),
        "finite_horizon_optimum": float(horizon_optimum),
        "v_star_start": float(v_star[0]),
        "diverged": np.asarray(metrics["diverged"][:, -1]).tolist(),
        "compile_s": compile_s,
        "train_s": train_s,
        "env_steps_per_s": num_seeds * int(metrics["env_steps"][0, -1]) / train_s,
    }


def print_table(results: dict) -> None:
    header = (
        f"{'map':<5} {'seeds':>5} {'steps/seed':>10} {'learned exact':>15} {'learned emp.':>13} "
        f"{'optimal seeds':>13} {'V^pi/V*':>7} {'Q* greedy':>9} {'best (H)':>8} {'train s':>8}"
    )
    print(header)
    print("-" * len(header))
    for name, r in results.items():
        exact = np.asarray(r["learned_success_exact"])
        empirical = np.asarray(r["learned_success_empirical"])
        print(
            f"{name:<5} {r['num_seeds']:>5} {r['env_steps_per_seed']:>10,} "
            f"{exact.mean():>8.3f}±{exact.std():.3f} "
            f"{empirical.mean():>6.3f}±{empirical.std():.3f} "
            f"{sum(r['learned_policy_optimal']):>9}/{r['num_seeds']:<3} "
            f"{np.mean(r['learned_discounted_value_start']) / r['v_star_start']:>7.3f} "
            f"{r['optimal_policy_success_exact']:>9.3f} {r['finite_horizon_optimum']:>8.3f} "
            f"{r['train_s']:>8.1f}"
        )
    print(
        "learned exact = P(goal within the step limit) of each seed's greedy policy (mean±std);"
        " learned emp. = success over evaluation episodes;\noptimal seeds = seeds whose greedy"
        " action maximises Q* in every state; V^pi/V* = mean discounted value of the greedy"
        " policies at the start over V*;\nQ* greedy = P(goal within the limit) of the greedy"
        " policy of Q*; best (H) = finite-horizon optimum (any policy)."
    )


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.q_learning", description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--episodes", type=int, default=1000, help="evaluation episodes per seed")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--maps", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument("--out", default=os.path.join("results", "q_learning.json"))
    args = parser.parse_args()

    provenance = machine.provenance()
    results = {}
    for name in args.maps:
        results[name] = benchmark_map(CONFIGS[name], args.seeds, args.episodes, args.seed)
    machine.finish(provenance)
    print_table(results)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"benchmark": "q_learning", "provenance": provenance, "results": results}, f,
                  indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
