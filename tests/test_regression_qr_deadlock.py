"""Regression guard: jax 0.10.x deadlocks on 2-core CPUs in batched QR (orthogonal init under vmap).

Measured on this project's 2-core machines: jit(vmap) of six 64x64 orthogonal inits over 8 seeds,
300 calls, hung 4 times in 4 tries on jax 0.10.x and never on jax 0.9.2. The repro runs in a
subprocess with a timeout, so a hang fails this test instead of hanging CI.
"""

import subprocess
import sys
import textwrap

import jax
import pytest

REPRO = textwrap.dedent(
    """
    import jax, jax.numpy as jnp
    from flax import linen as nn
    init = nn.initializers.orthogonal(jnp.sqrt(2.0))

    def six_inits(key):
        keys = jax.random.split(key, 6)
        return [init(k, (64, 64)) for k in keys]

    f = jax.jit(jax.vmap(six_inits))
    for i in range(300):
        out = f(jax.random.split(jax.random.key(i), 8))
    jax.block_until_ready(out)
    print("ok")
    """
)


def test_installed_jax_is_not_a_deadlocking_release():
    assert not jax.__version__.startswith("0.10."), (
        f"jax {jax.__version__} deadlocks in batched QR on 2-core CPUs; pyproject pins !=0.10.*"
    )


@pytest.mark.timeout(200)
def test_vmapped_orthogonal_init_does_not_hang():
    try:
        result = subprocess.run(
            [sys.executable, "-c", REPRO], capture_output=True, text=True, timeout=150
        )
    except subprocess.TimeoutExpired:
        pytest.fail("jit(vmap(orthogonal init)) hung for 150 s: the batched-QR deadlock is back")
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip().endswith("ok")


def test_the_declared_jax_requirement_excludes_the_deadlocking_releases():
    """The pin itself (the installed version above can only say what this machine has): every
    jax and jaxlib requirement in pyproject.toml refuses 0.10.x and admits the tested 0.9.2."""
    import tomllib
    from pathlib import Path

    from packaging.requirements import Requirement

    project = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    declared = [*project["project"]["dependencies"],
                *(r for extra in project["project"]["optional-dependencies"].values() for r in extra)]
    pins = [Requirement(r) for r in declared if Requirement(r).name in ("jax", "jaxlib")]
    assert pins, "no jax requirement found"
    for pin in pins:
        assert not pin.specifier.contains("0.10.0") and not pin.specifier.contains("0.10.2"), str(pin)
        assert pin.specifier.contains("0.9.2"), str(pin)
