"""Initial-state dispersions: reproducible samples from the seed, the Wilson interval, the config's ranges
refused with one line, and a reduced campaign end to end (real Ipopt solves of rk4 min-fuel, serial):
files written, reuse on a rerun, a larger run reusing the smaller one's samples."""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import ocp
from compare.sweeps import dispersion
from compare.sweeps.dispersion_report import wilson
from ocp.config import CONFIG_DIR, ConfigError

ROOT = Path(__file__).resolve().parent.parent
RANGES = {"m": [-0.1, 0.0], "r_x": [-0.5, 0.5], "r_y": [-0.5, 0.5], "r_z": [-0.5, 0.5],
          "v_x": [-0.25, 0.25], "v_y": [-0.25, 0.25], "v_z": [-0.25, 0.25]}



def _configs(folder: Path, replace: dict | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for f in CONFIG_DIR.glob("*.toml"):
        shutil.copy(f, folder / f.name)
    text = (folder / "dispersion.toml").read_text()
    for old, new in (replace or {}).items():
        assert old in text, old
        text = text.replace(old, new)
    (folder / "dispersion.toml").write_text(text)
    return folder


def test_samples_are_reproducible_from_the_seed():
    a = dispersion.draw_samples(RANGES, 20, 0)
    b = dispersion.draw_samples(RANGES, 20, 0)
    c = dispersion.draw_samples(RANGES, 20, 1)
    assert a == b
    assert all(x["offsets"] != y["offsets"] for x, y in zip(a, c))
    assert dispersion.draw_samples(RANGES, 5, 0) == a[:5]  # a prefix of a larger draw
    for s in a:
        for k, (lo, hi) in RANGES.items():
            assert lo <= s["offsets"][k] <= hi


def test_sample_problem_moves_only_the_initial_state():
    p = ocp.load_problem()
    s = dispersion.draw_samples(RANGES, 1, 3)[0]
    q = dispersion.sample_problem(p, s)
    dx = np.array(q.x_init) - np.array(p.x_init)
    assert dx[0] == pytest.approx(s["offsets"]["m"]) and dx[1] == pytest.approx(s["offsets"]["r_x"])
    assert dx[6] == pytest.approx(s["offsets"]["v_z"]) and np.all(dx[7:] == 0.0)
    assert q.r_final == p.r_final and q.m_wet == p.m_wet


def test_wilson_interval_on_known_values():
    lo, hi = wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.277533, abs=1e-6)        # z^2 / (n + z^2)
    assert wilson(10, 10) == pytest.approx([0.722467, 1.0], abs=1e-6)
    assert wilson(5, 10) == pytest.approx([0.2366, 0.7634], abs=5e-5)      # the tabulated 5/10 interval
    # each bound p0 is where the score test is on its edge: |p_hat - p0| = z sqrt(p0 (1 - p0) / n)
    for k, n in ((81, 100), (3, 200), (197, 200)):
        for p0 in wilson(k, n):
            assert abs(k / n - p0) == pytest.approx(1.959964 * np.sqrt(p0 * (1 - p0) / n), rel=1e-6)


@pytest.mark.parametrize("old, new, must", [
    ("r_x = [-0.5, 0.5]", "r_x = [0.5, -0.5]", "ranges.r_x"),                  # lo > hi
    ("v_z = [-0.25, 0.25]", "v_z = [-0.25, 5.0]", "ranges.v_z[1]"),           # beyond its stated bound
    ("m = [-0.1, 0.0]", "m = [-0.1, 0.1]", "ranges.m"),                        # m_init above m_wet
    ("v_y = [-0.25, 0.25]", "v_y = [-0.8, 0.25]", "V_max"),                    # a corner faster than V_max
    ("r_x = [-0.5, 0.5]", "r_x = [-0.5, true]", "ranges.r_x[1]"),             # a boolean is not a number
    ("seed = 0", "seed = -1", "sampling.seed"),
    ("samples = 200", "samples = 100000", "sampling.samples"),
    ('distribution = "uniform"', 'distribution = "normal"', "sampling.distribution"),
    ('mode = "nominal"', 'mode = "nominal"\nwram = 1', "start.wram"),           # unknown key
])
def test_bad_dispersion_config_is_one_line(tmp_path, run_cli, old, new, must):
    d = _configs(tmp_path / "cfg", {old: new})
    rc, _, err = run_cli(["--configs", d, "dispersion", "--workers", "0", "--out", tmp_path / "out"])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and must in err and "dispersion.toml" in err
    assert not (tmp_path / "out").exists()


def test_bad_samples_argument_is_one_line(tmp_path, run_cli):
    rc, _, err = run_cli(["dispersion", "--samples", "0", "--workers", "0", "--out", tmp_path / "out"])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--samples" in err


def test_missing_nominal_case_names_the_command(tmp_path, run_cli):
    rc, _, err = run_cli(["dispersion", "--samples", "1", "--methods", "rk4", "--objectives", "min-fuel",
                       "--workers", "0", "--results", tmp_path / "none", "--out", tmp_path / "out"])
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert "python -m compare --solver ipopt --methods rk4 --objectives min-fuel" in err


def test_reduced_campaign_end_to_end(tmp_path, run_cli):
    out = tmp_path / "disp"
    base = ["dispersion", "--methods", "rk4", "--objectives", "min-fuel", "--seed", "0", "--workers", "0",
            "--results", ROOT / "results", "--out", out]
    rc, text, _ = run_cli(base + ["--samples", "3"])
    assert rc == 0, text
    files = sorted((out / "cases" / "seed0" / "ipopt").glob("*.json"))
    assert [f.name for f in files] == [f"rk4_min-fuel_{i:04d}.json" for i in range(3)]
    summary = json.loads((out / "dispersion.json").read_text())
    for key in ("seed", "samples", "ranges", "start", "versions", "problem"):
        assert key in summary["meta"]
    (row,) = summary["rows"]
    for key in ("method", "name", "solver", "objective", "samples", "converged", "passed_ol", "converged_rate",
                "pass_rate", "pass_ci95", "converged_ci95", "median_eps_ol", "median_wall_s"):
        assert key in row
    assert row["samples"] == 3 and row["converged"] == 3  # rk4 min-fuel converges warm from its nominal answer
    assert row["pass_ci95"] == pytest.approx(wilson(row["passed_ol"], 3))
    assert summary["meta"]["sample_offsets"] == [s["offsets"] for s in dispersion.draw_samples(
        summary["meta"]["ranges"], 3, 0)]
    rec = json.loads(files[0].read_text())
    assert rec["offsets"] == summary["meta"]["sample_offsets"][0] and rec["fingerprint"]
    assert rec["x_init"][1] == pytest.approx(5.5 + rec["offsets"]["r_x"])
    for png in ("pass_rate.png", "eps_ol.png"):
        assert (out / png).stat().st_size > 0
    stamps = [f.stat().st_mtime_ns for f in files[1:]]
    files[0].write_text('{"index": 0, "method": "rk4"')  # a corrupt case: set aside and solved again
    rc, text, _ = run_cli(base + ["--samples", "4"])  # the first 3 are the same samples: reused
    assert rc == 0 and "(2 solved, 2 reused)" in text and "set aside" in text
    assert [f.stat().st_mtime_ns for f in files[1:]] == stamps
    assert (files[0].parent / f"{files[0].name}.bad-1").is_file()
    assert json.loads(files[0].read_text())["offsets"] == rec["offsets"]
    assert json.loads((out / "dispersion.json").read_text())["rows"][0]["samples"] == 4
    rc, text, _ = run_cli(base + ["--samples", "1", "--force"])
    assert rc == 0 and "(1 solved, 0 reused)" in text


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_shared_build_is_the_fresh_transcription_of_the_sample(solver):
    """The per-process shared build (bounds of node 0 set to the sample's initial state) is the sample's own
    Transcription: same bounds and rows, and the same warm solve, after the build has solved another sample
    (Fatrop's stage-wise NLP reads the bounds at every call, not at its build)."""
    from compare import solvers
    from ocp.transcription import Transcription

    assert solver in dispersion.SHARED_BUILD
    p = ocp.load_problem()
    smp = dispersion.draw_samples(RANGES, 2, 7)
    q = dispersion.sample_problem(p, smp[1])
    S = solvers.get(solver)
    nominal = dispersion.nominal_guess(ROOT / "results", solver, "rk4", "min-fuel")
    other = dispersion.sample_problem(p, smp[0])
    first, _ = dispersion.sample_transcription(p, other, "rk4", "min-fuel", solver)
    assert S.solve(first, dispersion.shifted_guess(nominal, other.x_init), S.load_options(), warm=True).success
    shared, is_shared = dispersion.sample_transcription(p, q, "rk4", "min-fuel", solver)
    fresh = Transcription(q, "rk4", objective="min-fuel")
    assert is_shared and shared is first and shared.problem == q
    for key in ("lbz", "ubz", "lbg", "ubg"):
        assert np.array_equal(getattr(shared, key), getattr(fresh, key)), key
    z = np.random.default_rng(0).uniform(0.5, 1.5, fresh.n_z)
    assert np.array_equal(shared.function("g")(z).full(), fresh.function("g")(z).full())
    guess = dispersion.shifted_guess(nominal, q.x_init)
    a = S.solve(shared, guess, S.load_options(), warm=True)
    b = S.solve(fresh, guess, S.load_options(), warm=True)
    assert a.success and b.success and a.stats["iterations"] == b.stats["iterations"]
    assert a.stats["build_s"] == 0.0 and b.stats["build_s"] > 0.0
    assert a.m_final == pytest.approx(b.m_final, abs=1e-12)
    assert np.allclose(a.X, b.X, atol=1e-10)


def test_a_subset_run_writes_the_summary_of_every_stored_case(tmp_path, run_cli, monkeypatch):
    """The summary is a view of the store (compare.store.view): a run naming a subset of what is stored, from
    committed records, solves nothing and writes the summary of the whole set byte for byte; an unreadable
    case it does not reach is named and left in place, not set aside."""
    results, out = tmp_path / "results", tmp_path / "disp"
    cases = out / "cases" / "seed0" / "ipopt"
    for folder in (results / "ipopt" / "cases", cases):
        folder.mkdir(parents=True)
    for m in ("rk4", "gl3"):
        for o in ("min-fuel", "max-fuel"):
            shutil.copy(ROOT / "results" / "ipopt" / "cases" / f"{m}_{o}.json", results / "ipopt" / "cases")
            for i in range(3):
                shutil.copy(ROOT / "results" / "dispersion" / "cases" / "seed0" / "ipopt" / f"{m}_{o}_{i:04d}.json",
                            cases)
    (cases / "rk6_min-fuel_0000.json").write_text('{"index": 0')
    called = []
    monkeypatch.setattr(dispersion, "run_case", lambda *a, **k: called.append(a))
    base = ["dispersion", "--seed", "0", "--workers", "0", "--results", results, "--out", out]
    rc, text, _ = run_cli(base + ["--samples", "3", "--methods", "gl3,rk4"])
    assert rc == 0 and "(0 solved, 12 reused)" in text, text
    whole = {f: (out / f).read_bytes() for f in ("dispersion.json", "dispersion.md")}
    rows = json.loads(whole["dispersion.json"])["rows"]
    assert [(r["method"], r["objective"], r["samples"]) for r in rows] == [
        ("rk4", "min-fuel", 3), ("gl3", "min-fuel", 3), ("rk4", "max-fuel", 3), ("gl3", "max-fuel", 3)]
    rc, text, _ = run_cli(base + ["--samples", "2", "--methods", "gl3", "--objectives", "max-fuel"])
    assert rc == 0 and "(0 solved, 2 reused)" in text and "left out of the dispersion summary" in text
    assert {f: (out / f).read_bytes() for f in whole} == whole and not called
    assert (cases / "rk6_min-fuel_0000.json").is_file()
    assert b"--methods rk4,gl3 " in whole["dispersion.md"]  # what the summary covers, in the config's order


@pytest.mark.parametrize("edit, must", [
    (lambda rec: rec["solution"]["U"][3].__setitem__(1, None), "solution.U"),
    (lambda rec: rec["solution"].update(X=[x[:13] for x in rec["solution"]["X"]]), "solution.X"),
])
def test_a_malformed_nominal_case_is_refused_naming_the_file(tmp_path, run_cli, monkeypatch, edit, must):
    """A nominal answer starts every sample: a malformed one would fail them all and read as a 0 % pass rate
    of the scheme. It is refused before any solve, in one line naming the file."""
    nominal = tmp_path / "results" / "ipopt" / "cases" / "gl2_max-fuel.json"
    nominal.parent.mkdir(parents=True)
    rec = json.loads((ROOT / "results" / "ipopt" / "cases" / nominal.name).read_text())
    edit(rec)
    nominal.write_text(json.dumps(rec))
    called = []
    monkeypatch.setattr(dispersion, "run_case", lambda *a, **k: called.append(a))
    rc, _, err = run_cli(["dispersion", "--samples", "2", "--methods", "gl2", "--objectives", "max-fuel", "--workers",
                       "0", "--results", tmp_path / "results", "--out", tmp_path / "disp"])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and str(nominal) in err and must in err, err
    assert not called and not (tmp_path / "disp" / "dispersion.json").exists()
