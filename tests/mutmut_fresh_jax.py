"""A pytest plugin for mutation testing only (docs/mutation_testing.md), loaded by mutmut's
`-p tests.mutmut_fresh_jax`: in mutmut's instrumented run, which records the functions each
test calls, JAX's caches are cleared before every test. Otherwise a test that hits a program
traced by an earlier test never calls the traced function, and mutmut would not run that test
against the function's mutants."""

import os

import pytest


@pytest.fixture(autouse=True)
def _fresh_jax_caches_while_mutmut_records_coverage():
    if os.environ.get("MUTANT_UNDER_TEST") == "stats":
        import jax

        jax.clear_caches()
    yield
