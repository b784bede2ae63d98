"""Why some REINFORCE seeds never leave -500 on Acrobot: Adam turns signal-free weights into drift.

When no episode of a batch reaches the goal, every episode gets the same rewards, so the weights
w_t carry no information about the actions; their expectation is 0 and what is left is noise
(the time index, the baseline's error). This script replaces REINFORCE's standardised weights by
pure i.i.d. N(0, 1) noise, so no update carries any signal, trains the default Config on
Acrobot-v1 for 250 updates, and records the policy entropy (ln 3 = 1.099 is uniform) and the
returns (and, first, how often a uniformly random policy reaches the goal in 500 steps): Adam's per-parameter normalisation turns the noise into steps of about a learning rate,
and the policy random-walks away from uniform, the way the failing seeds of
results/robustness.json do with their real weights.

    python -m benchmarks.probes.reinforce_noise_drift --seeds 8

Writes results/probes/reinforce_noise_drift.json.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks._common import PROBE_RESULTS_DIR, finish, provenance, write_json
from rljax.algos import reinforce
from rljax.core.config import to_dict


def noise_weights(x: jax.Array, mask: jax.Array) -> jax.Array:
    """N(0, 1) noise of x's shape, a fresh draw per update (keyed by the batch's contents)."""
    del mask
    bits = jax.lax.bitcast_convert_type(jnp.sum(x).astype(jnp.float32), jnp.int32)
    return jax.random.normal(jax.random.fold_in(jax.random.key(0), bits), x.shape, x.dtype)


def uniform_policy_success_rate(num_episodes: int, seed: int) -> float:
    """The fraction of 500-step Acrobot-v1 episodes a uniformly random policy ends at the goal."""
    import rljax

    env, params = rljax.make("Acrobot-v1")

    def episode(key):
        reset_key, key = jax.random.split(key)
        _, state = env.reset(reset_key, params)

        def step(carry, step_key):
            state, done, terminated_once = carry
            action_key, env_key = jax.random.split(step_key)
            action = jax.random.randint(action_key, (), 0, 3)
            _, state, _, terminated, truncated, _ = env.step(env_key, state, action, params)
            terminated_once = terminated_once | (terminated & ~done)
            return (state, done | terminated | truncated, terminated_once), None

        (_, _, reached), _ = jax.lax.scan(step, (state, False, False), jax.random.split(key, 500))
        return reached

    keys = jax.random.split(jax.random.key(seed), num_episodes)
    return float(jnp.mean(jax.jit(jax.vmap(episode))(keys)))


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.probes.reinforce_noise_drift",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args()
    block = provenance()
    success = uniform_policy_success_rate(10_000, args.seed)
    print(f"uniformly random policy: {success:.2%} of episodes reach the goal")
    # The mechanism without the defaults' remedies (entropy bonus, bootstrapped cuts).
    config = reinforce.Config(env_id="Acrobot-v1", baseline="value", **reinforce.EARLIER_DEFAULTS)
    reinforce.masked_standardise = noise_weights  # the weights REINFORCE standardises
    keys = jax.random.split(jax.random.key(args.seed), args.seeds)
    _, metrics = jax.jit(jax.vmap(reinforce.train, in_axes=(0, None)), static_argnums=1)(keys, config)
    entropy = np.asarray(metrics["entropy"])
    returns = np.asarray(metrics["episode_return"])
    every = 25
    print("entropy every 25 updates, per seed:\n", np.round(entropy[:, ::every], 2))
    write_json(PROBE_RESULTS_DIR / "reinforce_noise_drift.json", {
        "provenance": finish(block),
        "description": "REINFORCE on Acrobot-v1 with its weights replaced by N(0, 1) noise",
        "config": to_dict(config),
        "num_seeds": args.seeds,
        "every_updates": every,
        "entropy": entropy[:, ::every].tolist(),
        "episode_return": returns[:, ::every].tolist(),
        "uniform_entropy": float(np.log(3.0)),
        "uniform_policy_success_rate": success,
        "uniform_policy_episodes": 10_000,
        "min_entropy_per_seed": entropy.min(axis=1).tolist(),
        "seeds_below_half_uniform": int((entropy.min(axis=1) < 0.5 * np.log(3.0)).sum()),
    })


if __name__ == "__main__":
    main()
