"""Largest deviation of rljax's classic-control envs from Gymnasium, transition by transition.

Sets Gymnasium's state to ours, steps both with the same action, and reports the largest
observation and (relative) state deviation and the flag counts, in float32 and float64:
CartPole-v1 and Acrobot-v1 (tests/test_envs.py's harness), then Pendulum-v1, MountainCar-v0 and
MountainCarContinuous-v0 (tests/test_envs_classic.py's: relative obs, state and reward errors;
Box envs against Gymnasium under ClipAction, rljax's action rule). Writes results/env_parity.json
(or --out). Needs the test extra (gymnasium).

    python -m benchmarks.env_parity [--steps 5000] [--env Pendulum-v1 ...] [--out PATH]
"""

from __future__ import annotations

import argparse
import json
import os

import jax

from rljax.tools import machine
from tests import test_envs_classic as classic
from tests.test_envs import POLICIES, compare_with_gymnasium

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.env_parity", description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="transitions per policy")
    parser.add_argument("--env", action="append", default=None,
                        help="only this env id (repeatable); default: all five")
    parser.add_argument("--out", default=os.path.join(ROOT, "results", "env_parity.json"))
    args = parser.parse_args()
    provenance = machine.provenance()
    wanted = set(args.env) if args.env else set(POLICIES) | set(classic.POLICIES)
    unknown = wanted - set(POLICIES) - set(classic.POLICIES)
    if unknown:
        parser.error(f"unknown --env {sorted(unknown)}; known: {sorted(POLICIES) + sorted(classic.POLICIES)}")
    rows = []
    for precision in ("float32", "float64"):
        with jax.enable_x64(precision == "float64"):
            for env_id, policies in POLICIES.items():
                if env_id not in wanted:
                    continue
                for seed, (name, policy) in enumerate(policies):
                    obs_error, state_error, counts = compare_with_gymnasium(env_id, policy, args.steps, seed + 100)
                    rows.append({"precision": precision, "env_id": env_id, "policy": name,
                                 "transitions": args.steps, "max_obs_abs_error": obs_error,
                                 "max_state_rel_error": state_error, **counts})
            for env_id, policies in classic.POLICIES.items():
                if env_id not in wanted:
                    continue
                for seed, (name, policy, _) in enumerate(policies):
                    errors, counts = classic.compare_with_gymnasium(env_id, policy, args.steps, seed + 100)
                    rows.append({"precision": precision, "env_id": env_id, "policy": name,
                                 "transitions": args.steps, "max_obs_rel_error": errors["obs"],
                                 "max_state_rel_error": errors["state"],
                                 "max_reward_rel_error": errors["reward"], **counts})
    print("| precision | env | policy | transitions | max obs error | max rel state error "
          "| max rel reward error | terminated | truncated |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        obs = r.get("max_obs_abs_error", r.get("max_obs_rel_error"))
        reward = r.get("max_reward_rel_error")
        reward = "exact (asserted)" if reward is None else f"{reward:.3g}"
        print(f"| {r['precision']} | {r['env_id']} | {r['policy']} | {r['transitions']} | {obs:.3g} "
              f"| {r['max_state_rel_error']:.3g} | {reward} | {r['terminated']} | {r['truncated']} |")
    machine.finish(provenance)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as handle:
        json.dump({"rows": rows, "provenance": provenance,
                   "notes": "CartPole/Acrobot obs error is absolute; the others' obs, state and "
                            "reward errors are |ref - ours| / (1 + |ours|)"}, handle, indent=2)
    print("wrote", args.out)


if __name__ == "__main__":
    main()
