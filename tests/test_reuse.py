"""Fingerprint-keyed reuse of the divert, scp, adversarial and projection case files (compare.reuse)."""
import json
from pathlib import Path

from compare.store import provenance, reuse

ROOT = Path(__file__).resolve().parent.parent


def _setup(problem=1, options=None):
    return provenance.fingerprint(problem={"n": problem}, options=options or {"tol": 1e-8})


def test_fingerprinted_case_is_reused_only_when_it_matches(tmp_path):
    path = tmp_path / "c.json"
    fp = _setup()
    path.write_text(json.dumps({"status": "ok", "fingerprint": fp}))
    assert reuse.stored(path, fp, print) is not None
    msgs = []
    assert reuse.stored(path, _setup(options={"tol": 1e-6}), msgs.append) is None
    assert "options changed" in msgs[0] and "problem" not in msgs[0]


def test_case_without_fingerprint_is_recomputed_with_one_line(tmp_path):
    # a record written before fingerprints is stale, however well what it records matches the setup
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"status": "ok", "problem": {"n": 1}, "options": {"tol": 1e-8}}))
    msgs = []
    assert reuse.stored(path, _setup(), msgs.append) is None and path.exists()
    assert len(msgs) == 1 and "\n" not in msgs[0]
    assert msgs[0] == f"stored case {path} has no fingerprint (written before fingerprints existed); recomputing"
    from compare.store import view
    assert view.sound(path, _setup()) == (None, "stale: no fingerprint")


def test_failed_and_corrupt_cases_are_not_reused(tmp_path):
    path = tmp_path / "c.json"
    fp = _setup()
    path.write_text(json.dumps({"status": "exception: boom", "fingerprint": fp}))
    assert reuse.stored(path, fp, print) is None and path.exists()
    path.write_text("{")
    assert reuse.stored(path, fp, print) is None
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
                fp = divert.case_setup(p, site, m, s, cfg, vcfg, {})
                path = divert.case_path(ROOT / "results" / "divert", site["site"], m, s)
                assert reuse.stored(path, fp, print) is not None, path
                n += 1
    assert n == 252
    files = sorted((ROOT / "results" / "scvx" / "variants" / "cases").glob("*.json"))
    assert len(files) == 32  # 8 cases of each of the four recipes (compare.scp.VARIANTS)
    for f in files:
        v, rest = f.stem.split("_", 1)
        m, o = rest.rsplit("_", 1)
        fp = scp.case_setup(p, v, m, o, 300)
        assert reuse.stored(f, fp, print) is not None, f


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
        fp = adversarial.case_setup(p, q, cfg, refs, vcfg)
        path = R / "adversarial" / "cases" / f"{cfg['maximize']['method']}_{A.PREFIX}{q}.json"
        assert reuse.stored(path, fp, print) is not None, path
    files = sorted((R / "analysis" / "projection").glob("*/*.json"))
    assert len(files) == 7
    for f in files:
        start = "best-known" if f.stem.endswith("_warm") else "multistart"
        fp = projection.case_setup(p, f.parent.name, f.stem.split("_")[0], refs["max-fuel"], vcfg, start)
        assert reuse.stored(f, fp, print) is not None, f
