"""Closed-loop guidance (issue 29) on a reduced real case: 6 nodes, Ipopt, a few re-plans, no mocks.

The disturbances are reproducible from the seed and exactly nominal at zero; with no disturbances and
Delta >= t_f the closed loop is the open-loop replay of its plan; a re-plan that fails (an iteration cap
it cannot meet) or is late (a budget no solve meets) keeps the plan in use and is counted; a disturbance
changes the flight, the same way for the same seed; the nominal closed loop lands. The command: bad
config values end in one line before any solve, a reduced campaign writes its episodes, report and
figures and a rerun reuses them.
"""
import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import nlp
from compare.judge.replay import open_loop
from compare.judge.validate import load_validation
from compare.sweeps import closedloop_config as C
from compare.sweeps import dispersion, guidance
from compare.sweeps import disturbances as D
from ocp import load_problem
from ocp.config import CONFIG_DIR
from ocp.model import vector_field_np
from ocp.problem import IR, IV

NODES = 6


@pytest.fixture(scope="module")
def small():
    return dataclasses.replace(load_problem(), nodes=NODES)


@pytest.fixture(scope="module")
def cfg(small):
    c = C.load_config(problem=small)
    c["first_plan"] = "multistart"
    c["timing"] = {**c["timing"], "check_late": False}  # deterministic: no wall-clock judgement
    return c


def _options(**extra):
    return nlp.load_options(**{"multistart.s": [5.0], "multistart.lateral_thrust": [0.1], **extra})


def _fly(small, cfg, dist, period, options=None, **changes):
    return guidance.run_episode(small, "rk4", "ipopt", options or _options(), {**cfg, **changes}, dist, period,
                                load_validation())


def _box():
    return dispersion.load_config()["ranges"]


# --- disturbances ---------------------------------------------------------------------------------------
def test_disturbances_are_reproducible_per_episode_and_zero_is_nominal(cfg):
    d = cfg["disturbances"]
    a, b = D.draw(d, _box(), 0, 3), D.draw(d, _box(), 0, 3)
    assert a == b and a != D.draw(d, _box(), 0, 4) and a != D.draw(d, _box(), 1, 3)
    assert D.Disturbance.from_dict(json.loads(json.dumps(a.to_dict()))) == a
    assert D.draw(C.zero(d), None, 0, 3).is_zero and C.is_zero(C.zero(d)) and not C.is_zero(d)
    wider = {**d, "thrust": {**d["thrust"], "magnitude_error": [-0.1, 0.1]}}
    w = D.draw(wider, _box(), 0, 3)  # one range changed: every other draw as it was
    assert w.thrust_error != a.thrust_error and dataclasses.replace(w, thrust_error=a.thrust_error) == a


def test_true_vehicle_is_the_model_when_calm_and_the_wind_enters_the_air_load_only(small):
    rng = np.random.default_rng(1)
    x = np.array(small.x_init) + 0.1 * rng.standard_normal(14)
    u = np.array([3.0, 0.2, -0.1])
    assert np.array_equal(D.TrueVehicle(small, D.nominal()).field(0.3, x, u), vector_field_np(x, u, small))
    windy = D.TrueVehicle(small, dataclasses.replace(D.nominal(), wind_speed=0.2, wind_direction_deg=90.0))
    f, f0 = windy.field(0.3, x, u), vector_field_np(x, u, small)
    assert np.array_equal(f[IR], x[IV]) and not np.allclose(f[IV], f0[IV])
    still = x.copy()
    still[IV] = windy.wind(0.3, x)  # moving with the air: no air load at all
    calm = dataclasses.replace(small, rho=0.0)
    assert np.allclose(windy.field(0.3, still, u)[IV], vector_field_np(still, u, calm)[IV], atol=1e-14)


# --- the closed loop ----------------------------------------------------------------------------------
def test_nominal_closed_loop_with_period_beyond_tf_is_the_open_loop_replay(small, cfg):
    rec = _fly(small, cfg, D.nominal(), period=small.s_max)
    plan = rec["first_plan"]
    assert rec["status"] == "flown" and rec["replan_count"] == 0 and rec["t_touchdown"] == plan["s"]
    rep = open_loop(small, np.array(plan["U"]), plan["s"])
    assert np.allclose(rec["r_touchdown"], rep.X_nodes[-1, IR], rtol=0, atol=1e-8)
    assert np.allclose(rec["v_touchdown"], rep.X_nodes[-1, IV], rtol=0, atol=1e-8)
    assert rec["fuel"] == pytest.approx(small.x_init[0] - rep.X_nodes[-1, 0], abs=1e-9)


def test_nominal_closed_loop_lands_within_the_ol_tolerance(small, cfg):
    rec = _fly(small, cfg, D.nominal(), period=1.0)
    assert rec["status"] == "flown" and rec["replan_count"] == 4 and rec["used"] >= 3
    assert rec["position_error"] <= load_validation()["ol_tol"]


@pytest.mark.parametrize("why, options, timing", [
    ("failed", {"phase2.max_iter": 3}, {}),                       # a warm re-plan needs more than 3 iterations
    ("late", {}, {"check_late": True, "time_unit_s": 1e-9}),     # no solve meets a nanosecond budget
])
def test_a_failed_or_late_replan_keeps_the_plan_in_use_and_is_counted(small, cfg, why, options, timing):
    rec = _fly(small, cfg, D.nominal(), 1.0, options=_options(**options), timing={**cfg["timing"], **timing})
    n = rec["replan_count"]
    assert rec["status"] == "flown" and n == 4 and rec["used"] == 0 and rec[why] == n
    assert rec["failed" if why == "late" else "late"] == 0
    plan = rec["first_plan"]  # every re-plan dropped: the first plan flew all the way
    rep = open_loop(small, np.array(plan["U"]), plan["s"])
    assert rec["t_touchdown"] == pytest.approx(plan["s"], abs=1e-12)
    assert np.allclose(rec["r_touchdown"], rep.X_nodes[-1, IR], rtol=0, atol=1e-8)


def test_a_disturbance_changes_the_flight_the_same_way_for_a_seed(small, cfg):
    dist = D.draw(cfg["disturbances"], _box(), 0, 0)
    a, b = _fly(small, cfg, dist, 1.0), _fly(small, cfg, dist, 1.0)
    nominal = _fly(small, cfg, D.nominal(), 1.0)
    assert a["status"] == b["status"] == "flown"
    for key in ("r_touchdown", "v_touchdown", "t_touchdown", "fuel", "replan_count", "failed", "x_init_true"):
        assert a[key] == b[key], key
    assert [r["status"] for r in a["replans"]] == [r["status"] for r in b["replans"]]
    assert not np.allclose(a["r_touchdown"], nominal["r_touchdown"], atol=1e-6)
    assert a["x_init_true"][0] == pytest.approx(small.x_init[0] + dist.offsets["m"] + dist.mass_error)


# --- the command ---------------------------------------------------------------------------------------
def _configs(folder: Path, edits: dict) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for f in CONFIG_DIR.glob("*.toml"):
        shutil.copy(f, folder / f.name)
    for (name, old), new in edits.items():
        text = (folder / name).read_text()
        assert old in text, old
        (folder / name).write_text(text.replace(old, new))
    return folder


@pytest.mark.parametrize("old, new, must", [
    ("periods = [0.5]", "periods = [0.01]", "guidance.periods"),
    ("periods = [0.5]", "periods = [0.5, 0.5]", "guidance.periods"),
    ("min_time_to_go = 1.0", "min_time_to_go = 50.0", "guidance.min_time_to_go"),
    ("speed = [0.0, 0.2]", "speed = [0.3, 0.2]", "wind.speed"),
    ("gust_count = [0, 2]", "gust_count = [0, 2.5]", "wind.gust_count[1]"),
    ("misalignment_deg = [0.0, 0.5]", "misalignment_deg = [0.0, 9.0]", "thrust.misalignment_deg[1]"),
    ('distribution = "uniform"', 'distribution = "gaussian"', "distribution"),
    ("cp_offset = [-0.02, 0.02]", "cp_offset = [-0.02, 0.02]\ncp_ofset = 1", "vehicle.cp_ofset"),
    ("check_late = true", 'check_late = "yes"', "timing.check_late"),
])
def test_bad_closedloop_config_is_one_line(tmp_path, run_cli, old, new, must):
    d = _configs(tmp_path / "cfg", {("closedloop.toml", old): new})
    rc, _, err = run_cli(["--configs", d, "closedloop", "--workers", "0", "--out", tmp_path / "out"])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and must in err and "closedloop.toml" in err, err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv, must", [(["--periods", "0.5,x"], "--periods"), (["--episodes", "0"], "--episodes"),
                                        (["--nominal", "--seed", "3"], "--nominal")])
def test_bad_closedloop_argument_is_one_line(tmp_path, run_cli, argv, must):
    rc, _, err = run_cli(["closedloop", *argv, "--workers", "0", "--out", tmp_path / "out"])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and must in err, err


def _reduced(tmp_path) -> list:
    d = _configs(tmp_path / "cfg", {("rocket.toml", "nodes = 15"): f"nodes = {NODES}",
                                    ("closedloop.toml", 'first_plan = "nominal"'): 'first_plan = "multistart"',
                                    ("closedloop.toml", "check_late = true"): "check_late = false",
                                    ("study.toml", "s = [4.0, 5.0, 7.0, 10.0, 14.0]"): "s = [5.0]",
                                    ("study.toml", "lateral_thrust = [0.1, 0.3, 1.0]"): "lateral_thrust = [0.1]"})
    return ["--configs", d, "--problem", d / "rocket.toml", "closedloop", "--methods", "rk4", "--solver", "ipopt",
            "--periods", "1.5", "--out", tmp_path / "out"]


def test_reduced_campaign_writes_episodes_and_report_and_a_rerun_reuses_them(tmp_path, run_cli):
    base = _reduced(tmp_path)
    out = tmp_path / "out"
    rc, text, err = run_cli(base + ["--nominal", "--workers", "0"])
    assert rc == 0, err
    rc, text, err = run_cli(base + ["--episodes", "2", "--workers", "0"])
    assert rc == 0 and "(2 flown, 0 reused)" in text, err
    files = sorted((out / "cases" / "seed0" / "ipopt").glob("*.json"))
    assert [f.name for f in files] == ["rk4_d1.5_0000.json", "rk4_d1.5_0001.json"]
    rec = json.loads(files[0].read_text())
    for key in ("fingerprint", "seed", "versions", "disturbance", "guidance", "position_error", "replans",
                "solve_s_max", "solve_s_p95", "path_violation", "fuel", "planned_fuel"):
        assert key in rec, key
    summary = json.loads((out / "closedloop.json").read_text())
    (nominal,), (row,) = summary["nominal"], summary["campaign"]
    assert nominal["episodes"] == 1 and row["episodes"] == 2 and row["method"] == "rk4" and row["period"] == 1.5
    for key in ("landed_ci95", "pass_ci95", "median_position_error", "p90_position_error", "solve_s_p95"):
        assert key in row
    md = (out / "closedloop.md").read_text()
    assert "Reduced campaign" in md and "--episodes 2 --seed 0 --solver ipopt --methods rk4 --periods 1.5" in md
    for png in ("touchdown.png", "solve_time.png", "fuel.png", "trajectory.png"):
        assert (out / png).stat().st_size > 0
    rc, text, err = run_cli(base + ["--episodes", "3", "--workers", "0"])  # the first 2 are the same draws
    assert rc == 0 and "(1 flown, 2 reused)" in text, err


@pytest.mark.slow
def test_reduced_campaign_on_a_local_cluster_is_the_serial_one(tmp_path, run_cli):
    base = _reduced(tmp_path)
    rc, _, err = run_cli(base + ["--episodes", "2", "--workers", "0"])
    assert rc == 0, err
    serial = {f.name: json.loads(f.read_text()) for f in (tmp_path / "out" / "cases" / "seed0" / "ipopt").glob("*.json")}
    rc, text, err = run_cli(base + ["--episodes", "2", "--workers", "2", "--force"])
    assert rc == 0 and "Dask LocalCluster, 2 worker processes" in text and "(2 flown, 0 reused)" in text, err
    for name, rec in serial.items():
        again = json.loads((tmp_path / "out" / "cases" / "seed0" / "ipopt" / name).read_text())
        for key in ("r_touchdown", "v_touchdown", "fuel", "replan_count", "failed"):
            assert again[key] == rec[key], (name, key)


def test_landed_and_pass_are_marked_from_stored_numbers_under_the_current_tolerances(tmp_path):
    from compare.sweeps.closedloop_report import marks, rows

    judge = {"velocity_tol": 0.05, "attitude_tol_deg": 5.0, "rate_tol": 0.05, "path_tol": 1e-3}
    flown = {"status": "flown", "position_error": 5e-3, "velocity_error": 0.01, "attitude_error_deg": 1.0,
             "rate_error": 0.01, "max_path_violation": 0.0, "fuel": 0.4, "planned_fuel": 0.38, "replans": [],
             "path_violation": {"speed": -0.1}}
    assert marks(flown, judge, 1e-2) == {"landed": True, "passed": True}
    assert marks(flown, judge, 1e-3) == {"landed": False, "passed": False}
    assert marks({**flown, "velocity_error": 0.2}, judge, 1e-2) == {"landed": True, "passed": False}
    assert marks({"status": "no first plan"}, judge, 1e-2) == {"landed": False, "passed": False}
    recs = {("ipopt", "rk4", 0.5, i): ({**flown, "position_error": 0.1} if i == 2 else flown) for i in range(3)}
    (row,) = rows(recs, judge, 1e-2, tmp_path, "min-fuel")
    assert (row["episodes"], row["landed"], row["passed"], row["table1_ol"]) == (3, 2, 2, None)
    assert row["median_fuel_ratio"] == pytest.approx(0.4 / 0.38) and row["max_position_error"] == 0.1


def test_attitude_error_is_the_rotation_angle_and_keeps_small_angles():
    import math

    def mul(a, b):  # Hamilton product, scalar last (configs: problem.md)
        return np.concatenate([a[3] * b[:3] + b[3] * a[:3] + np.cross(a[:3], b[:3]), [a[3] * b[3] - a[:3] @ b[:3]]])
    ref = np.array([0.0, math.sin(0.2), 0.0, math.cos(0.2)])
    for deg in (3.0, 1e-6):
        h = math.radians(deg) / 2
        assert guidance.attitude_error_deg(mul(ref, np.array([math.sin(h), 0.0, 0.0, math.cos(h)])), ref) \
            == pytest.approx(deg, rel=1e-6)


@pytest.mark.parametrize("solver", ["ipopt", "scvx", "fatrop"])
def test_a_time_to_go_below_s_min_lets_the_replans_ask_for_that_short_a_landing(small, solver):
    """s_min bounds the landing's duration; a re-plan within min_time_to_go < s_min of touchdown may ask for
    t_f down to min_time_to_go (the bound of s, in the shared build and in a fresh one), and no lower."""
    assert guidance.final_time_floor(small, {"min_time_to_go": 0.25}) == 0.25
    assert guidance.final_time_floor(small, {"min_time_to_go": 3.0}) == small.s_min
    for floor, want in ((0.25, 0.25), (None, small.s_min)):
        planner = guidance.Planner(small, "rk4", solver, {}, "min-fuel", floor)
        tr = planner.transcription(planner.problem_from(np.array(small.x_init)))
        assert tr.lbz[tr.ix_s] == want and tr.ubz[tr.ix_s] == small.s_max
        assert np.all(np.delete(tr.lbz, tr.ix_s) == np.delete(planner.transcription(
            planner.problem_from(np.array(small.x_init))).lbz, tr.ix_s))


def test_a_short_final_replan_lands_below_s_min(small, cfg):
    """Nominal, Delta = 0.5, re-planning down to a time to go of 0.3: the last re-plan is shorter than
    s_min, and the touchdown error is no worse than flying the last s_min out."""
    dist = D.nominal()
    short = _fly(small, cfg, dist, 0.5, min_time_to_go=0.3)
    long = _fly(small, cfg, dist, 0.5, min_time_to_go=1.0)
    assert short["status"] == long["status"] == "flown"
    last = [r for r in short["replans"] if r["used"]][-1]
    assert last["s"] < small.s_min and len(short["replans"]) > len(long["replans"])
    assert short["position_error"] <= long["position_error"] * 1.01


def test_every_committed_episode_draws_its_disturbance_again_bit_for_bit():
    """The draw is part of an episode's fingerprint: drawn again it must give the stored bits in any
    process, or the stored episode is left out as stale (a gust axis normalized through BLAS differed in
    its last bit between processes)."""
    from compare.sweeps import closedloop as CL

    p = load_problem()
    c = C.load_config(problem=p)
    root = Path(__file__).resolve().parents[1] / "results" / "closedloop" / "cases"
    files = sorted((root / "seed0").glob("*/*.json"))
    assert files
    draws = {}
    for f in files:
        rec = json.loads(f.read_text())
        i = rec["index"]
        if i not in draws:
            draws[i] = json.loads(json.dumps(CL.episode_disturbance({**c, "seed": 0}, i).to_dict()))
        assert draws[i] == rec["disturbance"], f"{f.parent.name}/{f.name}"
    assert D.norm3(np.array([3.0, 4.0, 12.0])) == 13.0
