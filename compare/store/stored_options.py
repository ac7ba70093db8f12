"""How the store hashes SCvx options: which recorded options a fingerprint hashes. The solver package only
validates options; judging a stored record against today's options is the store's business, so the
compatibility tables live here.
"""
from __future__ import annotations

from scvx.options import ALGORITHMS

# Options added after records were fingerprinted, each with (option, value): while that option has that
# value the added one leaves the arithmetic as it was before it existed. `fingerprint_view` leaves them out
# then, so adding an option does not make every stored solve stale.
ADDED_OPTIONS = {
    "conic_solver": ("conic_solver", "clarabel"),
    "compiled": ("compiled", False),
    "condense": ("condense", False),
    "dense_blocks": ("dense_blocks", False),
    "qoco": ("conic_solver", "clarabel"),
    "qoco_custom": ("conic_solver", "clarabel"),
    "acceleration": ("acceleration", "none"),
    "aa_memory": ("acceleration", "none"),
    **{k: ("curvature_scaling", "none") for k in ("curvature_scaling", "curv_over", "curv_down", "curv_min")},
    **{k: ("polish", "none") for k in ("polish", "polish_trigger", "polish_act_tol", "polish_stat_tol",
                                        "polish_mult_tol", "polish_max_iter", "polish_max_changes",
                                        "polish_max_gap")},
}

# Revisions of code whose arithmetic the options do not show: (option, value) -> revision, e.g.
# {("polish", "newton"): 2}. A change that moves the iterates of solves under that setting adds or bumps
# its entry, and `fingerprint_view` adds it as "code_<option>", so the records solved before go stale while
# every other record stays valid. Revision 1 (no entry, no key) is everything up to the first bump.
CODE_REVISIONS: dict = {}


# The NLP families' (Ipopt's, Fatrop's) tables added after records were fingerprinted, each with the body
# that leaves the arithmetic as it was before the table existed: `nlp_view` leaves it out then.
ADDED_NLP_TABLES = {"build": {"compiled_functions": False}}


def nlp_view(o: dict) -> dict:
    """An NLP family's options as a fingerprint hashes them: without the added tables at their neutral body."""
    return {k: v for k, v in o.items() if not (k in ADDED_NLP_TABLES and v == ADDED_NLP_TABLES[k])}


def is_scvx(options) -> bool:
    """A recorded options dict of the SCvx family (it names one of its variants)."""
    return isinstance(options, dict) and options.get("algorithm") in ALGORITHMS


def fingerprint_view(o: dict) -> dict:
    """The options a fingerprint hashes: all but the added options at their neutral setting, with the
    code revisions (`CODE_REVISIONS`) of the settings they hold."""
    view = {k: v for k, v in o.items()
            if not (k in ADDED_OPTIONS and o.get(ADDED_OPTIONS[k][0], ADDED_OPTIONS[k][1]) == ADDED_OPTIONS[k][1])}
    for (key, value), revision in CODE_REVISIONS.items():
        if o.get(key) == value:
            view[f"code_{key}"] = revision
    return view

