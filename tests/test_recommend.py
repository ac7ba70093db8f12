"""`python -m compare recommend` on synthetic stored sweeps (no solving): the cheapest passing scheme and
the runner-up, Table I + dispersion alone at N = 15, a mesh sweep at other N, the budget filter, the
dispersion threshold, nothing passing, and the one-line message naming the command of a missing sweep."""
import json
from pathlib import Path

import pytest

from ocp import methods as M
from compare.sweeps.dispersion_report import wilson



def _cell(ok=True, ol=True, ref=True, eps=1e-3):
    return {"status": "Solve_Succeeded" if ok else "Maximum_Iterations_Exceeded", "success": ok, "optim": True,
            "ol": ol, "eps_ol": eps if ol else 5e-2, "ref_ol": ref, "eps_ref_ol": 2e-3 if ref else 3e-2}


def _table1(folder: Path, cells: dict, nodes=15):
    rows = [{"id": m, "name": m.upper(), "min_fuel": _cell(), "max_fuel": c} for m, c in cells.items()]
    _write(folder / "ipopt" / "table1.json", {"meta": {"solver": "ipopt", "problem": {"nodes": nodes}}, "rows": rows})


def _dispersion(folder: Path, rows: dict, nodes=15, objective="max-fuel"):
    out = []
    for m, (passed, n, solve_s) in rows.items():
        out.append({"method": m, "name": m.upper(), "solver": "ipopt", "objective": objective, "samples": n,
                    "converged": n, "passed_ol": passed, "converged_rate": 1.0, "pass_rate": passed / n,
                    "pass_ci95": wilson(passed, n), "converged_ci95": wilson(n, n), "median_eps_ol": 1e-3,
                    "median_wall_s": solve_s + 1.0, "median_solve_s": solve_s, "min_solve_s": solve_s / 2,
                    "max_solve_s": solve_s * 2, "median_iterations": 20})
    _write(folder / "dispersion" / "dispersion.json",
           {"meta": {"seed": 0, "samples": 200, "ranges": {}, "start": {}, "versions": {},
                     "problem": {"nodes": nodes}}, "rows": out})


def _mesh(folder: Path, rows: list):
    """rows: (nodes, method, max-fuel cell, median warm-solve seconds) in the mesh.json schema."""
    out = []
    for n, m, c, t in rows:
        out.append({"nodes": n, "method": m, "name": m.upper(), "solver": "ipopt",
                    "min_fuel": {k: c[k] for k in ("status", "optim", "ol", "eps_ol")},
                    "max_fuel": {k: c[k] for k in ("status", "optim", "ol", "ref_ol", "eps_ol", "eps_ref_ol")},
                    "warm_solve_s": {"min-fuel": {"median": t, "min": t, "max": t, "repeats": 5, "iterations": 9},
                                     "max-fuel": {"median": t, "min": 0.8 * t, "max": 1.3 * t, "repeats": 5,
                                                  "iterations": 12}},
                    "workers": 1})
    _write(folder / "mesh" / "mesh.json", {"meta": {"solver": "ipopt", "nodes": sorted({r[0] for r in rows})},
                                           "rows": out})


def _write(path: Path, data):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data))


@pytest.fixture
def n15(tmp_path):
    """Table I + dispersion at N = 15: rk4 fails OL; trapezoidal passes its marks but was not in the
    campaign; rk6 cheapest but its dispersion pass rate is too low; gl2 and gl3 pass, gl2 cheaper."""
    _table1(tmp_path, {"rk4": _cell(ol=False), "rk6": _cell(), "gl2": _cell(), "gl3": _cell(),
                       "trapezoidal": _cell()})
    _dispersion(tmp_path, {"rk4": (0, 200, 0.05), "rk6": (150, 200, 0.06), "gl2": (200, 200, 0.12),
                           "gl3": (197, 200, 0.20)})
    return tmp_path


def test_table1_and_dispersion_alone_at_n15(n15, run_cli):
    rc, out, _ = run_cli(["recommend", "--results", n15, "--json"])
    assert rc == 0
    res = json.loads(out)
    assert res["recommended"] == "gl2" and res["runner_up"] == "gl3"
    why = {r["method"]: r["fails"] for r in res["rows"]}
    assert why["rk4"][0] == "OL ×" and why["trapezoidal"] == ["not in the dispersion campaign", "no warm-solve time"]
    assert why["rk6"] and why["rk6"][0].startswith("dispersion pass CI low")
    gl2 = next(r for r in res["rows"] if r["method"] == "gl2")
    assert gl2["sources"]["marks"].endswith("table1.json") and gl2["sources"]["warm_solve_s"].endswith("dispersion.json")
    assert any("mesh.json not found" in n for n in res["notes"])  # what a mesh sweep would add is said
    rc, out, _ = run_cli(["recommend", "--results", n15])
    assert rc == 0 and f"**Recommended: {M.get('gl2').name}**" in out and f"Runner-up: {M.get('gl3').name}" in out


def test_budget_filter_and_nothing_passing(n15, run_cli):
    rc, out, _ = run_cli(["recommend", "--results", n15, "--json", "--budget-ms", "150"])
    res = json.loads(out)
    assert res["recommended"] == "gl2" and res["runner_up"] is None   # gl3 (200 ms) is over the budget
    rc, out, _ = run_cli(["recommend", "--results", n15, "--budget-ms", "100"])
    assert rc == 1 and "No scheme passes the stress test within the budget" in out
    assert f"Closest: {M.get('gl2').name}" in out


def test_mesh_sweep_at_another_n(n15, run_cli):
    _mesh(n15, [(20, "rk4", _cell(), 0.030), (20, "rk6", _cell(ref=False), 0.020), (20, "gl2", _cell(), 0.090),
                (20, "gl3", _cell(), 0.150), (15, "gl2", _cell(), 0.080), (15, "gl3", _cell(), 0.070)])
    rc, out, _ = run_cli(["recommend", "--nodes", "20", "--results", n15, "--json"])
    res = json.loads(out)
    assert rc == 0 and res["recommended"] == "rk4" and res["runner_up"] == "gl2"  # rk6: Ref OL ×
    assert any("no dispersion campaign at N = 20" in n for n in res["notes"])
    # at N = 15 the mesh sweep's marks and times, and the dispersion criterion still applies
    rc, out, _ = run_cli(["recommend", "--nodes", "15", "--results", n15, "--json"])
    res = json.loads(out)
    assert res["recommended"] == "gl3" and res["runner_up"] == "gl2"
    assert next(r for r in res["rows"] if r["method"] == "gl3")["sources"]["warm_solve_s"].endswith("mesh.json")


def test_min_fuel_needs_no_ref_ol(tmp_path, run_cli):
    _table1(tmp_path, {"rk4": _cell(ref=False), "gl2": _cell()})
    _dispersion(tmp_path, {"rk4": (200, 200, 0.03), "gl2": (200, 200, 0.05)}, objective="min-fuel")
    rc, out, _ = run_cli(["recommend", "--results", tmp_path, "--objective", "min-fuel", "--json"])
    assert json.loads(out)["recommended"] == "rk4"


@pytest.mark.parametrize("argv, must", [
    (["--nodes", "20"], "python -m compare mesh --nodes 20"),
    (["--nodes", "15"], "python -m compare dispersion"),
])
def test_missing_sweep_names_the_command(tmp_path, run_cli, argv, must):
    _table1(tmp_path, {"gl2": _cell()})
    rc, out, err = run_cli(["recommend", "--results", tmp_path, *argv])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and must in err and not out


def test_bad_arguments_are_one_line(tmp_path, run_cli):
    for argv, must in ((["--budget-ms", "-5"], "--budget-ms"), (["--nodes", "1"], "--nodes")):
        rc, _, err = run_cli(["recommend", "--results", tmp_path, *argv])
        assert rc == 2 and len(err.strip().splitlines()) == 1 and must in err


def _closedloop(folder: Path, nominal: dict, campaign: dict | None = None, nodes=15, period=0.5):
    """nominal: method -> touchdown error (landed when <= 1e-2); campaign: method -> (passed, episodes)."""
    def row(m, episodes, landed, passed, err):
        return {"solver": "ipopt", "method": m, "name": m.upper(), "period": period, "episodes": episodes,
                "flown": episodes, "landed": landed, "passed": passed, "pass_ci95": wilson(passed, episodes),
                "median_position_error": err}
    nom = [row(m, 1, int(err <= 1e-2), int(err <= 1e-2), err) for m, err in nominal.items()]
    camp = [row(m, n, p, p, 1e-2) for m, (p, n) in (campaign or {}).items()]
    _write(folder / "closedloop" / "closedloop.json",
           {"meta": {"problem": {"nodes": nodes}, "objective": "min-fuel"}, "nominal": nom, "campaign": camp})


def test_the_nominal_closed_loop_must_land(n15, run_cli):
    """gl2 passes every open-loop criterion but its nominal closed loop misses: gl3 is recommended; rk6 was
    not flown in closed loop and fails for that; the campaign is evidence only (min_pass_ci_low = 0)."""
    _closedloop(n15, {"gl2": 5e-2, "gl3": 1e-9, "rk4": 1e-7, "trapezoidal": 1e-3}, {"gl3": (3, 20)})
    rc, out, _ = run_cli(["recommend", "--results", n15, "--json"])
    res = json.loads(out)
    assert rc == 0 and res["recommended"] == "gl3" and res["runner_up"] is None
    why = {r["method"]: r["fails"] for r in res["rows"]}
    assert why["gl2"] == ["nominal closed loop does not land"]
    assert "not in the nominal closed loop" in why["rk6"]
    gl3 = next(r for r in res["rows"] if r["method"] == "gl3")
    assert gl3["closedloop"]["passed"] == 3 and gl3["closedloop"]["nominal_landed"] is True
    assert gl3["sources"]["closedloop"].endswith("closedloop.json")
    rc, out, _ = run_cli(["recommend", "--results", n15])
    assert "the nominal closed loop (Delta = 0.5) lands" in out and "✓ 1.00e-09; 3/20" in out


def test_a_closed_loop_at_another_n_or_period_is_not_read(n15, run_cli):
    for kw in ({"nodes": 20}, {"period": 1.0}):
        _closedloop(n15, {"gl2": 5e-2, "gl3": 1e-9}, **kw)
        rc, out, _ = run_cli(["recommend", "--results", n15, "--json"])
        res = json.loads(out)
        assert res["recommended"] == "gl2" and all(r["closedloop"] is None for r in res["rows"])
        assert any("no closed loop of ipopt" in n for n in res["notes"])


def test_the_campaign_pass_rate_is_a_criterion_when_configured(n15, run_cli, tmp_path_factory):
    import shutil
    configs = tmp_path_factory.mktemp("configs")
    shutil.copytree(Path(__file__).resolve().parents[1] / "configs", configs, dirs_exist_ok=True)
    text = (configs / "recommend.toml").read_text().replace("min_pass_ci_low = 0.0", "min_pass_ci_low = 0.5")
    (configs / "recommend.toml").write_text(text)
    _closedloop(n15, {"gl2": 1e-8, "gl3": 1e-9}, {"gl2": (5, 20), "gl3": (20, 20)})
    rc, out, _ = run_cli(["--configs", configs, "recommend", "--results", n15, "--json"])
    res = json.loads(out)
    assert rc == 0 and res["recommended"] == "gl3"
    assert next(r for r in res["rows"] if r["method"] == "gl2")["fails"][0].startswith("closed-loop pass CI low")


def test_a_bad_closed_loop_file_is_one_line(n15, run_cli):
    _write(n15 / "closedloop" / "closedloop.json", {"meta": {"problem": {"nodes": 15}}, "nominal": [{"solver": 3}]})
    rc, out, err = run_cli(["recommend", "--results", n15])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "closedloop.json" in err and "nominal[0]" in err
    assert "python -m compare closedloop" in err
