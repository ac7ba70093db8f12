"""The paper's NNZ counts: its lifted schemes counted with the stage derivatives as variables."""
from ocp import load_problem

from compare import paper
from compare.analyses import footprint


def test_the_stage_derivative_form_counts_the_papers_gl2_and_trbdf2():
    p = load_problem()
    gl2, tr = footprint.k_form(p, "gl2"), footprint.two_step_trbdf2(p)
    assert gl2["vars"] == paper.PROPERTIES["gl2"][5] and tr["vars"] == paper.PROPERTIES["trbdf2"][5]
    for got, mid in ((gl2, "gl2"), (tr, "trbdf2")):
        assert abs(got["nnz"] - paper.PROPERTIES[mid][6]) <= 0.002 * paper.PROPERTIES[mid][6]
