"""The one cell formatter (compare/fmt.py), and the generated reports it writes: the committed Markdown is
what the code makes of the committed JSON beside it, so a formatter change that would alter a table shows
here, without a solve."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from compare.sweeps import dispersion_report, mesh, mesh_report
from compare import fmt, report
from ocp import load_problem

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "results"


@pytest.mark.parametrize("v", [None, math.nan, float("nan"), np.nan, np.float32("nan"), np.float64("nan")])
def test_missing_values_are_a_dash(v):
    assert fmt.missing(v)
    assert fmt.num(v, ".3g") == fmt.sci(v) == fmt.fixed(v, 6) == fmt.mark(v) == "-"
    assert fmt.num(v, ".2e", empty="—") == "—"


@pytest.mark.parametrize("v", [0, 0.0, False, True, -1.5, np.float64(2.5), np.int64(3), math.inf])
def test_present_values_are_not_missing(v):
    assert not fmt.missing(v)


def test_formats_are_plain_format_specs():
    v = 0.000138
    assert fmt.sci(v) == f"{v:.2e}" == "1.38e-04" and fmt.sci(v, 1) == "1.4e-04"
    assert fmt.fixed(2.73749) == "2.737" and fmt.fixed(1.6188484, 6) == "1.618848" and fmt.fixed(12.6, 0) == "13"
    assert fmt.num(0.0721, ".3g") == "0.0721" and fmt.num(5, ".2e") == "5.00e+00"
    assert fmt.num(np.float64(1.5), ".1f") == "1.5"


def test_marks_keep_each_table_glyphs():
    assert (fmt.mark(True), fmt.mark(False), fmt.mark(None)) == ("✓", "×", "-")
    assert (fmt.mark(True, "Y", "N"), fmt.mark(False, "Y", "N")) == ("Y", "N")  # the study's progress line
    assert fmt.mark(None, empty="—") == "—"  # the analysis
    assert fmt.mark(np.bool_(True)) == "✓" and fmt.mark(0) == "×"


def _committed(path: Path) -> str:
    if not path.is_file():
        pytest.skip(f"{path.relative_to(ROOT)} is not committed")
    return path.read_text()


def test_table1_markdown_is_made_from_its_json():
    data = json.loads(_committed(RESULTS / "ipopt" / "table1.json"))
    refs = {o: json.loads((RESULTS / "reference" / f"{o}.json").read_text()) for o in ("min-fuel", "max-fuel")}
    md = report.table1_markdown(data["rows"], "ipopt", refs)
    md += "\n\n## Against the paper's Table I\n\n" + report.paper_comparison(data["rows"])[0] + "\n"
    assert md == _committed(RESULTS / "ipopt" / "table1.md")


def test_mesh_markdown_is_made_from_its_json():
    data = json.loads(_committed(RESULTS / "mesh" / "mesh.json"))
    md = mesh_report.markdown(data, mesh.table1_marks(RESULTS, data["meta"]["solver"]))
    assert md == _committed(RESULTS / "mesh" / "mesh.md")


def test_dispersion_markdown_is_made_from_its_json():
    data = json.loads(_committed(RESULTS / "dispersion" / "dispersion.json"))
    assert dispersion_report.markdown(data["rows"], data["meta"]) == _committed(RESULTS / "dispersion" / "dispersion.md")


def test_methods_table_marks():
    """Symplecticity and A-stability as marks (computed from the coefficients), as `python -m compare methods`."""
    lines = report.methods_markdown(report.methods_rows(load_problem(), "paper", ("rk4", "gl2"))).splitlines()
    assert lines[2].startswith("| 1 | RK4 | explicit | 4 | 4 | × | × |")
    assert lines[3].startswith("| 2 | Gauss-Legendre 2s (GL2) | implicit | 4 | 2 | ✓ | ✓ |")
