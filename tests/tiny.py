"""Tiny configs of every algorithm, for tests that exercise the machinery around training."""

from __future__ import annotations

from rljax import algos

TINY = {
    "ppo": dict(num_envs=2, num_steps=16, total_timesteps=2 * 16 * 3, num_minibatches=2, update_epochs=1),
    "reinforce": dict(num_envs=2, total_timesteps=2 * 500 * 2, policy_hidden=(8,), value_hidden=(8,)),
    "dqn": dict(num_envs=2, buffer_size=64, batch_size=8, total_timesteps=48, learning_starts=8,
                train_frequency=2, target_update_interval=8, epsilon_decay_steps=20, hidden_sizes=(8,)),
    "q_learning": dict(num_envs=2, num_steps=10, total_timesteps=2 * 10 * 3),
    "pqn": dict(num_envs=2, num_steps=16, total_timesteps=2 * 16 * 3, num_minibatches=2, update_epochs=1,
                hidden_sizes=(8,)),
    "sac": dict(num_envs=2, buffer_size=64, batch_size=8, total_timesteps=48, learning_starts=8,
                train_frequency=2, actor_hidden=(8,), critic_hidden=(8,)),
    "td3": dict(num_envs=2, buffer_size=64, batch_size=8, total_timesteps=48, learning_starts=8,
                train_frequency=2, actor_hidden=(8,), critic_hidden=(8,)),
}


def tiny_config(algo_name: str, **overrides):
    """A config of `algo_name` that trains in a second or two."""
    module = algos.get(algo_name)
    return module.Config(**{**TINY[algo_name], **overrides})


def tiny_flags(algo_name: str) -> list[str]:
    """The same tiny config as command-line flags."""
    flags = []
    for name, value in TINY[algo_name].items():
        values = [str(v) for v in value] if isinstance(value, tuple) else [str(value)]
        flags += ["--" + name.replace("_", "-"), *values]
    return flags


def raw(tree):
    """`tree` with typed PRNG keys replaced by their raw uint32 data, as numpy (comparable)."""
    import jax
    import numpy as np

    def plain(x):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            x = jax.random.key_data(x)
        return np.asarray(x)

    return jax.tree.map(plain, tree)


def numpy_mlp(layers: dict, x, activation):
    """Dense_0 ... Dense_k of a flax parameter dict, `activation` between them, in float64: an
    MLP's forward pass written in numpy, to check networks and their fields against."""
    import numpy as np

    x = np.asarray(x, np.float64)
    names = sorted(layers, key=lambda name: int(name.split("_")[1]))
    for index, name in enumerate(names):
        x = x @ np.asarray(layers[name]["kernel"], np.float64) + np.asarray(layers[name]["bias"], np.float64)
        if index < len(names) - 1:
            x = activation(x)
    return x


def assert_trees_differ(a, b):
    """Fail, naming the leaves compared, if every leaf of `a` equals the same leaf of `b`
    (typed keys compared through their data): the opposite of chex.assert_trees_all_equal."""
    import jax
    import numpy as np

    chex_paths = [jax.tree_util.keystr(path) for path, _ in jax.tree_util.tree_leaves_with_path(a)]
    leaves_a, leaves_b = jax.tree.leaves(raw(a)), jax.tree.leaves(raw(b))
    assert len(leaves_a) == len(leaves_b), f"the trees differ in structure: {len(leaves_a)} vs {len(leaves_b)} leaves"
    if all(np.array_equal(x, y) for x, y in zip(leaves_a, leaves_b)):
        raise AssertionError(f"the trees are equal in every leaf: {', '.join(chex_paths) or '(none)'}")


# The suite compiles at LLVM -O0 (tests/conftest.py), where compiling is quick and running slow.
# A test whose own run is most of its time (thousands of sequential gradient steps) compiles at
# -O2 instead: about 2 s more compile for a run several times shorter (the SAC probe: 6.7 s ->
# 1.2 s of run for 2 s more compile, on the 2-core EPYC).
def run_optimized(function, *args):
    """`jax.jit(function)(*args)`, compiled at rljax's own LLVM level (`cache.OPTIMIZATION_LEVEL`)
    whatever the suite's: for tests whose run, not compile, takes most of their time."""
    import jax

    from rljax.runtime import cache

    options = {"xla_backend_optimization_level": cache.OPTIMIZATION_LEVEL}
    return jax.jit(function).lower(*args).compile(options)(*args)
