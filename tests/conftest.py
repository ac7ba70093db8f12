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
    return _small_options()


def _small_options():
    import nlp

    return nlp.load_options(**{"multistart.s": [5.0], "multistart.lateral_thrust": [0.1]})


@pytest.fixture(scope="session")
def min_fuel_refs(tmp_path_factory):
    """(folder, references) of the min-fuel best-known minimizer of configs/rocket.toml under Ipopt with
    `small_options`, solved once a test run (gl3 and dop853, the costly part of every reduced study); the
    folder holds `reference/min-fuel.json`, for tests to copy into their own `--out`."""
    from compare.judge.reference import ensure_references
    from ocp import load_problem

    out = tmp_path_factory.mktemp("min_fuel_refs")
    refs = ensure_references(load_problem(), "ipopt", out, ("min-fuel",), options=_small_options(),
                             progress=lambda *_: None)
    return out, refs


@pytest.fixture
def run_cli(capsys):
    """run_cli(argv) -> (exit status, stdout, stderr) of `python -m compare` run in this process."""
    def run(argv):
        import compare.cli as cli

        try:
            rc = cli.main([str(a) for a in argv])
        except SystemExit as exc:
            rc = exc.code
        out, err = capsys.readouterr()
        return rc, out, err
    return run
