"""Fingerprint-keyed reuse of the divert, scp, adversarial and projection case files (compare.reuse)."""
import json
from pathlib import Path

from compare import provenance, reuse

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
    from compare import divert, scp
    from compare.validate import load_validation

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
    assert len(files) == 24
    for f in files:
        v, rest = f.stem.split("_", 1)
        m, o = rest.rsplit("_", 1)
        fp, leg = scp.case_setup(p, v, m, o, 300)
        assert reuse.stored(f, fp, leg, print) is not None, f
