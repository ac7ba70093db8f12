"""Fingerprint-keyed reuse of the divert, scp, adversarial and projection case files (compare.reuse)."""
import json
from pathlib import Path

from compare.store import provenance, reuse

ROOT = Path(__file__).resolve().parent.parent


def _setup(problem=1, options=None):
    options = options or {"tol": 1e-8}
    fp = provenance.fingerprint(problem={"n": problem}, options=options)

    def legacy(rec):
        return {"problem": (rec.get("problem"), {"n": problem}), "options": (rec.get("options"), options)}
    return fp, legacy


def test_fingerprinted_case_is_reused_only_when_it_matches(tmp_path):
    path = tmp_path / "c.json"
    fp, leg = _setup()
    path.write_text(json.dumps({"status": "ok", "fingerprint": fp}))
    assert reuse.stored(path, fp, leg, print) is not None
    msgs = []
    fp2, leg2 = _setup(options={"tol": 1e-6})
    assert reuse.stored(path, fp2, leg2, msgs.append) is None
    assert "options changed" in msgs[0] and "problem" not in msgs[0]


def test_legacy_case_is_compared_on_what_it_records(tmp_path):
    path = tmp_path / "c.json"
    fp, leg = _setup()
    path.write_text(json.dumps({"status": "ok", "problem": {"n": 1}, "options": {"tol": 1e-8}}))
    assert reuse.stored(path, fp, leg, print) is not None
    msgs = []
    fp2, leg2 = _setup(problem=2)
    assert reuse.stored(path, fp2, leg2, msgs.append) is None and "problem changed" in msgs[0]
    path.write_text(json.dumps({"status": "ok", "problem": {"n": 1}}))  # options not recorded: changed
    msgs = []
    assert reuse.stored(path, fp, leg, msgs.append) is None and "options changed" in msgs[0]


def test_failed_and_corrupt_cases_are_not_reused(tmp_path):
    path = tmp_path / "c.json"
    fp, leg = _setup()
    path.write_text(json.dumps({"status": "exception: boom", "fingerprint": fp}))
    assert reuse.stored(path, fp, leg, print) is None and path.exists()
    path.write_text("{")
    assert reuse.stored(path, fp, leg, print) is None
    assert not path.exists() and (tmp_path / "c.json.bad-1").exists()


def test_committed_divert_and_variants_cases_are_reused():
    from ocp import load_problem
    from compare.sweeps import divert, scp
    from compare.judge.validate import load_validation

    p, cfg, vcfg = load_problem(), divert.load_divert(), load_validation()
    n = 0
    for site in cfg["sites"]:
        for m in cfg["methods"]:
            for s in cfg["solvers"]:
                fp, leg = divert.case_setup(p, site, m, s, cfg, vcfg, {})
                path = divert.case_path(ROOT / "results" / "divert", site["site"], m, s)
                assert reuse.stored(path, fp, leg, print) is not None, path
                n += 1
    assert n == 252
    files = sorted((ROOT / "results" / "scvx" / "variants" / "cases").glob("*.json"))
    assert len(files) == 32  # 8 cases of each of the four recipes (compare.scp.VARIANTS)
    for f in files:
        v, rest = f.stem.split("_", 1)
        m, o = rest.rsplit("_", 1)
        fp, leg = scp.case_setup(p, v, m, o, 300)
        assert reuse.stored(f, fp, leg, print) is not None, f


def test_committed_adversarial_and_projection_cases_are_reused():
    from ocp import adversary as A, load_problem
    from compare.sweeps import adversarial
    from compare.analyses import projection
    from compare.judge.reference import load_reference
    from compare.judge.validate import load_validation

    p, vcfg, R = load_problem(), load_validation(), ROOT / "results"
    refs = {n: load_reference(R, n) for n in ("max-fuel", "min-fuel")}
    cfg = A.load_config()
    for q in cfg["p"]:
        fp, leg = adversarial.case_setup(p, q, cfg, refs, vcfg)
        path = R / "adversarial" / "cases" / f"{cfg['maximize']['method']}_{A.PREFIX}{q}.json"
        assert reuse.stored(path, fp, leg, print) is not None, path
    files = sorted((R / "analysis" / "projection").glob("*/*.json"))
    assert len(files) == 7
    for f in files:
        start = "best-known" if f.stem.endswith("_warm") else "multistart"
        fp, leg = projection.case_setup(p, f.parent.name, f.stem.split("_")[0], refs["max-fuel"], vcfg, start)
        assert reuse.stored(f, fp, leg, print) is not None, f


def test_an_option_the_recorded_variant_never_reads_is_no_difference():
    first = {"algorithm": "scvx", "lam": 5.0, "sigma": 10.0, "ptr_weight": 0.01}
    now = {"algorithm": "scvx", "lam": 5.0, "sigma": 3.0, "ptr_weight": 0.1, "kkt_tol": 1e-5}
    assert reuse.legacy_changes({"options": (first, now)}) == []
    # the second-order variant reads sigma (and a changed option every variant reads counts for all)
    assert reuse.legacy_changes({"options": (dict(first, algorithm="second-order"),
                                             dict(now, algorithm="second-order"))}) == ["options"]
    assert reuse.legacy_changes({"options": (first, dict(now, lam=6.0))}) == ["options"]
    # an options dict of another solver is compared as it is
    assert reuse.legacy_changes({"options": ({"tol": 1e-8, "sigma": 1.0}, {"tol": 1e-8, "sigma": 2.0})}) == ["options"]


def test_variant_only_names_real_options():
    from compare.store.stored_options import VARIANT_ONLY
    from scvx.options import ALGORITHMS, KEYS

    assert set(VARIANT_ONLY) <= set(KEYS)
    assert all(set(users) <= set(ALGORITHMS) for users in VARIANT_ONLY.values())


def test_removed_option_is_a_difference_unless_at_its_no_op_value():
    assert reuse.legacy_changes({"options": ({"a": 1, "sigma_active": 0.0}, {"a": 1})}) == []
    assert reuse.legacy_changes({"options": ({"a": 1, "sigma_active": 1.0}, {"a": 1})}) == ["options"]
    assert reuse.legacy_changes({"options": ({"a": 1, "b": 2}, {"a": 1})}) == ["options"]
