"""Check that a speed change to an environment left its results bit for bit the same.

Loads `rljax/envs/<module>.py` as committed at REV (default HEAD) next to the working tree's,
steps both through the same random-action trajectories (jit + scan, vmapped and not, with
auto-reset) and compares every output bitwise:

    python -m benchmarks.probes.env_bitwise_check --module acrobot --rev HEAD [--x64]
"""

from __future__ import annotations

import argparse
import importlib.util
import pathlib
import subprocess
import sys
import tempfile

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]

CLASS_NAMES = {"cartpole": "CartPole", "acrobot": "Acrobot"}


def load_committed(module: str, rev: str):
    source = subprocess.run(
        ["git", "-C", str(REPO_ROOT), "show", f"{rev}:rljax/envs/{module}.py"],
        check=True, capture_output=True, text=True,
    ).stdout
    path = pathlib.Path(tempfile.mkdtemp()) / f"committed_{module}.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location(f"committed_{module}", path)
    loaded = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = loaded  # dataclasses look their module up there
    spec.loader.exec_module(loaded)
    return loaded


def trajectories(env, num_envs: int | None, num_steps: int, seed: int):
    """All step outputs [T, (N,) ...] of a random-action run, as a flat list of arrays."""
    import jax

    params = env.default_params
    reset, step = env.reset, env.step
    if num_envs is not None:
        reset = jax.vmap(reset, in_axes=(0, None))
        step = jax.vmap(step, in_axes=(0, 0, 0, None))

    def split(key):
        return key if num_envs is None else jax.random.split(key, num_envs)

    shape = () if num_envs is None else (num_envs,)

    def run(key):
        key, reset_key = jax.random.split(key)
        _, state = reset(split(reset_key), params)

        def body(carry, _):
            key, state = carry
            key, action_key, step_key = jax.random.split(key, 3)
            action = jax.random.randint(action_key, shape, 0, env.num_actions)
            obs, state, reward, terminated, truncated, info = step(
                split(step_key), state, action, params
            )
            out = (obs, state, reward, terminated, truncated, info["final_observation"])
            return (key, state), out

        return jax.lax.scan(body, (key, state), None, num_steps)[1]

    return [jax.device_get(x) for x in jax.tree.leaves(jax.jit(run)(jax.random.key(seed)))]


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.probes.env_bitwise_check",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--module", choices=tuple(CLASS_NAMES), required=True)
    parser.add_argument("--rev", default="HEAD")
    parser.add_argument("--x64", action="store_true")
    parser.add_argument("--steps", type=int, default=4000)
    args = parser.parse_args()

    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", args.x64)
    import rljax.envs

    importlib.import_module(f"rljax.envs.{args.module}")
    new_env = getattr(rljax.envs, CLASS_NAMES[args.module])()
    old_env = getattr(load_committed(args.module, args.rev), CLASS_NAMES[args.module])()
    total = 0
    for num_envs in (None, 16):
        for seed in (0, 1):
            new = trajectories(new_env, num_envs, args.steps, seed)
            old = trajectories(old_env, num_envs, args.steps, seed)
            for a, b in zip(new, old, strict=True):
                assert a.dtype == b.dtype and a.shape == b.shape, (a.dtype, b.dtype)
                if not np.array_equal(a.view(np.uint8), b.view(np.uint8)):
                    raise SystemExit(f"DIFFERENT: N={num_envs} seed={seed} dtype={a.dtype}")
            ends = np.logical_or(new[-3], new[-2])  # leaves: ..., terminated, truncated, final_obs
            dones = int(np.sum(ends))
            total += args.steps * (num_envs or 1)
            print(f"  N={num_envs} seed={seed}: {args.steps} steps, dtype {new[0].dtype}, "
                  f"{dones} episode ends: identical")
    print(f"{args.module} vs {args.rev} ({'float64' if args.x64 else 'float32'}): "
          f"{total} transitions bitwise identical")


if __name__ == "__main__":
    main()
