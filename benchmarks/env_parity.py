"""Largest deviation of rljax's CartPole-v1 and Acrobot-v1 from Gymnasium, transition by transition.

Sets Gymnasium's state to ours, steps both with the same action, and reports the largest
observation and (relative) state deviation and the flag counts, in float32 and float64.
Writes results/env_parity.json. Needs the test extra (gymnasium).

    python benchmarks/env_parity.py [--steps 5000] [--out results/env_parity.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import jax  # noqa: E402

from rljax import machine  # noqa: E402
from tests.test_envs import POLICIES, compare_with_gymnasium  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="transitions per policy")
    parser.add_argument("--out", default=os.path.join(ROOT, "results", "env_parity.json"))
    args = parser.parse_args()
    provenance = machine.provenance()
    rows = []
    for precision in ("float32", "float64"):
        with jax.enable_x64(precision == "float64"):
            for env_id, policies in POLICIES.items():
                for seed, (name, policy) in enumerate(policies):
                    obs_error, state_error, counts = compare_with_gymnasium(env_id, policy, args.steps, seed + 100)
                    rows.append({"precision": precision, "env_id": env_id, "policy": name,
                                 "transitions": args.steps, "max_obs_abs_error": obs_error,
                                 "max_state_rel_error": state_error, **counts})
    print(f"| precision | env | policy | transitions | max abs obs error | max rel state error | terminated | truncated |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['precision']} | {r['env_id']} | {r['policy']} | {r['transitions']} | {r['max_obs_abs_error']:.3g} "
              f"| {r['max_state_rel_error']:.3g} | {r['terminated']} | {r['truncated']} |")
    machine.finish(provenance)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as handle:
        json.dump({"rows": rows, "provenance": provenance}, handle, indent=2)
    print("wrote", args.out)


if __name__ == "__main__":
    main()
