"""Test-run defaults: sweeps run serially in the test process (and in the processes tests start) unless a
test asks for workers; the tests about Dask pass `workers=` / `--workers` themselves."""
import os

os.environ.setdefault("TJUDGE_WORKERS", "0")


import pytest


@pytest.fixture(scope="module")
def problem():
    """The problem of configs/rocket.toml (a module may define its own)."""
    from ocp import load_problem

    return load_problem()


@pytest.fixture(scope="module")
def small_options():
    """Ipopt options with one symmetry-breaking start instead of the full multi-start set."""
    import nlp

    return nlp.load_options(**{"multistart.s": [5.0], "multistart.lateral_thrust": [0.1]})
