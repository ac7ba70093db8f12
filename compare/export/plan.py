"""What the exported C program needs, computed once in Python from the variant it mirrors.

The mirrored variant is the `ptr` recipe (scvx/recipes.py) with the qoco-custom conic back-end: PTR's
subproblem written by `scvx.conic.ClarabelSubproblem`, handed to the QOCOGEN solver generated for its
pattern. Every iteration changes values only, and every value of QOCO's arrays (P, c, A_eq, b_eq, G, h)
is either a constant of the build or one parameter entry put in place (a Jacobian entry, an offset -c_k,
a bound, a penalty weight, a gradient entry), or, in the T_min rows, affine in the reference thrust
direction. So the C side needs no subproblem code, only index maps (data over code):

    A_eq[jac_eq[i]] = jac_nz[jac_src[i]]      b_eq[c_eq[r]] = -c_r        h[lo_h[j]] = -lo_j   ...

The maps are read off the Python subproblem itself: `ClarabelSubproblem.set` is called with marked
values (one group of parameters at a time, the rest zero) and the marks are found in its data, then split
into QOCO's equality and cone rows by the back-end's own `RowSplit`. `check_assembly` then holds the
maps against `set` at random values: what the C program writes is what Python hands the solver.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ocp import methods as M
from ocp.problem import NU, NX
from ocp.transcription import OBJECTIVES as ALL_OBJECTIVES
from ocp.transcription import StageKind
from scvx.backends.base import RowSplit, check_cones
from scvx.build import subproblem_for
from scvx.models.ptr import PTR
from scvx.recipes import SOLVERS

RECIPE = "ptr"            # the Python variant the C loop mirrors (docs/export.md says why this one)
CONIC_SOLVER = "qoco-custom"  # the same generated solver, so the conic arithmetic is the same code
# Linear objectives: their gradient is a constant the program carries; a nonlinear one (the J_r
# adversary's) would need its own generated functions and rows.
OBJECTIVES = ("min-fuel", "max-fuel")


class ExportError(ValueError):
    """The export cannot be made or checked (a scheme or objective it does not take, a build or run that
    failed): one line, naming the value and what is allowed."""


def exportable_schemes() -> tuple[str, ...]:
    """The schemes the export takes: every one (explicit, lifted implicit, BDF), each on its own pattern."""
    return tuple(M.ALL_IDS)


def check_scheme(method_id: str) -> None:
    if method_id not in M.ALL_IDS:
        raise ExportError(f"--method {method_id!r} is not a scheme; allowed: {', '.join(exportable_schemes())}")


def check_objective(objective: str) -> None:
    from ocp import adversary

    if objective in OBJECTIVES:
        return
    if objective in ALL_OBJECTIVES:
        what = "not exported (no objective: nothing for the guidance to optimize)"
    elif adversary.is_objective(objective):
        what = "not exported (nonlinear, with constraint rows of its own)"
    else:
        what = "unknown"
    raise ExportError(f"--objective {objective!r}: {what}; allowed: {', '.join(OBJECTIVES)}")


def export_options(**overrides):
    """The mirrored variant's options: the ptr recipe on the qoco-custom back-end."""
    return SOLVERS[RECIPE].load_options(conic_solver=CONIC_SOLVER, **overrides)


@dataclass
class Plan:
    """Everything the C program is compiled with (arrays are numpy; `csource` writes them as C)."""
    method: str
    objective: str
    nodes: int
    sizes: dict                  # n_z, n_free, n_dyn, N, K, ix_U, ix_s, QOCO's n, m, p, l, nsoc, nnz's
    arrays: dict                 # name -> numpy array (ints or doubles), see `make_plan`
    scalars: dict                # the PTR loop's options and the guess's numbers
    settings: dict               # QOCO settings set after its defaults
    socs: list                   # second-order cone sizes
    functions: list              # the CasADi Functions the program calls (g_dyn, jac_g_dyn)
    qoco_folder: str             # the qoco-custom build folder holding the generated solver's sources
    qoco_build: dict = field(default_factory=dict)


def _values(L, nf, nd):
    """Parameter values of the subproblem, all zero (the base the marks are found against)."""
    return {"J": [np.zeros((b.rows.stop - b.rows.start, b.cols.size)) for b in L.lin.blocks],
            "c": [np.zeros(b.rows.stop - b.rows.start) for b in L.lin.blocks],
            "thrust_dir": {k: np.zeros(NU) for k in L.control_sites}, "lam": np.zeros(nd), "eta": 0.0,
            "zbar": np.zeros(nf), "lo": np.zeros(nf), "hi": np.zeros(nf), "q_free": np.zeros(nf),
            "H_blocks": [None] * len(L.lin.blocks), "H_objective": None, "H_diag": np.zeros(nf), "sigma": 0.0}


def _data(sub):
    return sub.A.data.copy(), sub.b.copy(), sub.q.copy(), sub.P.data.copy()


def _marks_in(arr, base, marks, sign=1.0):
    """For each mark (1, 2, ... as floats) the positions of arr (changed from base) holding sign * mark."""
    changed = np.nonzero(arr != base)[0]
    where = {}
    for pos in changed:
        mk = sign * arr[pos]
        i = int(round(mk)) - 1
        if mk != i + 1 or not 0 <= i < marks:
            raise ExportError(f"internal: subproblem data position {pos} holds {arr[pos]!r}, not a mark")
        where.setdefault(i, []).append(int(pos))
    return where


def _one_each(where, n, what):
    out = np.empty(n, np.int64)
    for i in range(n):
        if len(where.get(i, ())) != 1:
            raise ExportError(f"internal: {what} entry {i} lands at {len(where.get(i, ()))} places, expected one")
        out[i] = where[i][0]
    return out


def make_plan(t, o=None) -> Plan:
    """The plan of a transcription under the mirrored variant (builds the Python subproblem and its
    generated solver if they are not cached)."""
    check_scheme(t.method.id)
    check_objective(t.objective_name)
    o = o if o is not None else export_options()
    L, sub, _ = subproblem_for(t, o)  # generates and compiles the QOCOGEN solver on a new pattern
    if not L.linear_objective or not L.curvature or L.condensed or L.tr_norm != "inf":
        raise ExportError("internal: the export mirrors PTR on the lifted, box-region subproblem with a linear "
                          "objective")
    info = sub.build_info() or {}
    nf, nd, nb = L.n_free, L.n_dyn, len(L.lin.blocks)
    p, l, socs = check_cones(sub.cone_list)
    split = RowSplit(sub.A, p)
    n_eq, n_g = split.top_pos.size, split.bottom_pos.size
    part = np.empty(sub.A.nnz, np.int64)         # A position -> index in A_eq (>= 0) or -(1 + index in G)
    part[split.top_pos] = np.arange(n_eq)
    part[split.bottom_pos] = -1 - np.arange(n_g)

    def eq_index(pos, what):
        if np.any(part[pos] < 0):
            raise ExportError(f"internal: a {what} entry is not in an equality row")
        return part[pos]

    def g_index(pos, what):
        if np.any(part[pos] >= 0):
            raise ExportError(f"internal: a {what} entry is not in a cone row")
        return -1 - part[pos]

    def h_index(bpos, what):
        if np.any(np.asarray(bpos) < p):
            raise ExportError(f"internal: a {what} entry is not in a cone row")
        return np.asarray(bpos) - p

    v0 = _values(L, nf, nd)
    sub.set(v0)
    A0, b0, q0, P0 = _data(sub)

    # the Jacobian: block entries marked 1, 2, ... in block order, found in A
    v = _values(L, nf, nd)
    off = 0
    for J in v["J"]:
        J[:] = off + 1 + np.arange(J.size).reshape(J.shape)
        off += J.size
    sub.set(v)
    where = _marks_in(sub.A.data, A0, off)
    # CasADi's nonzeros of jac_g_dyn (its CCS order, what the generated function returns) -> block entries
    jac_fun = t.function("jac_g_dyn")
    rows, cols = (np.asarray(a, np.int64) for a in jac_fun.sparsity_out(0).get_triplet())
    is_free = L.pos_free[cols] >= 0
    starts = np.array([b.rows.start for b in L.lin.blocks])
    mark_of = -np.ones(rows.size, np.int64)
    offsets = np.cumsum([0] + [J.size for J in v["J"]])
    for n in np.nonzero(is_free)[0]:
        k = int(np.searchsorted(starts, rows[n], side="right") - 1)
        b = L.lin.blocks[k]
        j = int(np.searchsorted(b.cols, cols[n]))
        if j >= b.cols.size or b.cols[j] != cols[n]:
            raise ExportError(f"internal: Jacobian column {cols[n]} is not in interval block {k}")
        mark_of[n] = offsets[k] + (rows[n] - b.rows.start) * b.cols.size + j
    src = np.nonzero(mark_of >= 0)[0]
    landed = [where.get(int(mk), []) for mk in mark_of[src]]
    if any(len(w) != 1 for w in landed) or sum(len(w) for w in where.values()) != src.size:
        raise ExportError("internal: the Jacobian's free nonzeros and the subproblem's Jacobian entries differ")
    dst = eq_index(np.array([w[0] for w in landed], np.int64), "Jacobian")
    # row-major within each row, as the dense block product J_k z[cols] sums them
    order = np.lexsort((mark_of[src], rows[src]))
    jac = {"jac_src": src[order], "jac_eq": dst[order], "jac_row": rows[src][order], "jac_col": cols[src][order]}

    def placed(key, n, target, sign=1.0, per=1):
        """Where the entries of parameter `key` (n of them, marked) land in `target` (A, b, q or P)."""
        vv = _values(L, nf, nd)
        marks = 1.0 + np.arange(n)
        if key == "c":
            vv["c"] = [marks[b.rows] for b in L.lin.blocks]
        else:
            vv[key] = marks
        sub.set(vv)
        arr, base = {"b": (sub.b, b0), "q": (sub.q, q0), "P": (sub.P.data, P0)}[target]
        w = _marks_in(arr, base, n, sign)
        if per == 1:
            return _one_each(w, n, key)
        if any(len(w.get(i, ())) != per for i in range(n)):
            raise ExportError(f"internal: {key} entries do not land {per} times each")
        return np.array([w[i] for i in range(n)], np.int64)

    c_b = placed("c", nd, "b", sign=-1.0)
    if np.any(c_b >= p):
        raise ExportError("internal: an offset c is not in an equality row")
    lo_h = h_index(placed("lo", nf, "b", sign=-1.0), "lower bound")
    hi_h = h_index(placed("hi", nf, "b"), "upper bound")
    lam_q = placed("lam", nd, "q", per=2)
    qf_q = placed("q_free", nf, "q")

    # PTR's quadratic part: a constant diagonal (the proximal term), so P is a constant of the build
    diag = np.asarray(PTR().quadratic(L, None, None, o, None)[2], float)
    vv = _values(L, nf, nd)
    vv["H_diag"] = diag
    sub.set(vv)
    P_const = sub.P.data.copy()

    # T_min rows: affine in each site's reference direction e_k
    t_g, t_site, t_A0, t_DA = [], [], [], []
    t_h, t_hsite, t_b0, t_Db = [], [], [], []
    for k in L.control_sites:
        cols_e, bs = [], []
        for i in range(NU):
            vv = _values(L, nf, nd)
            vv["thrust_dir"][k][i] = 1.0
            sub.set(vv)
            cols_e.append(sub.A.data - A0)
            bs.append(sub.b - b0)
        DA, Db = np.stack(cols_e, axis=1), np.stack(bs, axis=1)
        pa, pb = np.nonzero(np.any(DA != 0, axis=1))[0], np.nonzero(np.any(Db != 0, axis=1))[0]
        t_g += list(g_index(pa, "T_min")); t_site += [k] * pa.size; t_A0 += list(A0[pa]); t_DA += list(DA[pa])
        t_h += list(h_index(pb, "T_min")); t_hsite += [k] * pb.size; t_b0 += list(b0[pb]); t_Db += list(Db[pb])

    Aeq0, G0 = split.values(A0)
    arrays = {
        "free": L.free, "fixed": L.fixed, "fixed_value": L.z_fixed_values, "lbz": t.lbz, "ubz": t.ubz,
        "scale_free": L.scale_free, "lbf": L.lbf, "ubf": L.ubf, "grad": L.grad, "lam0": L.penalty_rows(o),
        "H_diag": diag, **jac, "c_eq": c_b, "lo_h": lo_h, "hi_h": hi_h, "lam_q1": lam_q[:, 0], "lam_q2": lam_q[:, 1],
        "qf_q": qf_q, "P_const": P_const, "Aeq_base": Aeq0, "G_base": G0, "beq_base": b0[:p], "h_base": b0[p:],
        "q_base": q0, "control_sites": np.array(L.control_sites, np.int64),
        "t_g": np.array(t_g, np.int64), "t_site": np.array(t_site, np.int64), "t_A0": np.array(t_A0, float),
        "t_DA": np.array(t_DA, float).reshape(-1, NU), "t_h": np.array(t_h, np.int64),
        "t_hsite": np.array(t_hsite, np.int64), "t_b0": np.array(t_b0, float),
        "t_Db": np.array(t_Db, float).reshape(-1, NU), "soc": np.array(socs, np.int64),
    }
    # the lifted stages' guess (Transcription.stage_guess): (1 - c_i) x_k + c_i x_{k+1} per lifted stage
    if t.project_quaternion:
        raise ExportError("internal: the export takes the unprojected maps only")
    sp = t.stage_plan
    kinds = sp.kind if sp is not None else []  # BDF: no stages
    arrays["stage_c"] = np.array([sp.c[i] for i, kind in enumerate(kinds) if kind is StageKind.LIFTED], float)
    if t.n_z - t.ix_Y != t.K * NX * arrays["stage_c"].size:
        raise ExportError("internal: the lifted variables are not the lifted stages of every interval")
    if not np.array_equal(L.fixed[:NX], np.arange(NX)):
        raise ExportError("internal: the initial state is not the first fixed block of z")
    if not np.array_equal(L.tr_free, np.arange(nf)):
        raise ExportError("internal: the trust region does not bound every free variable")
    g_sp = t.function("g_dyn").sparsity_out(0)
    if not g_sp.is_dense():
        raise ExportError("internal: g_dyn has structural zero rows; the export takes dense ones")
    prob = t.problem
    sizes = {"n_z": t.n_z, "ix_Y": t.ix_Y, "n_stages": int(arrays["stage_c"].size), "n_free": nf,
             "n_fixed": L.fixed.size, "n_dyn": nd, "n_blocks": nb, "N": t.N, "K": t.K, "ix_U": t.ix_U,
             "ix_s": t.ix_s, "n": sub.n_var, "m": sub.n_rows - p, "p": p, "l": l, "nsoc": len(socs),
             "Pnnz": sub.P.nnz, "Aeq_nnz": n_eq, "G_nnz": n_g, "jac_nnz": int(rows.size), "n_jac": int(src.size),
             "n_sites": len(L.control_sites), "n_tA": len(t_g), "n_tb": len(t_h)}
    g_norm = float(np.linalg.norm(prob.g_I))
    scalars = {"max_iter": o.max_iter, "max_failures": o.max_failures, "ptr_radius": o.ptr_radius,
               "ptr_step_tol": o.ptr_step_tol, "feas_tol": o.feas_tol, "vc_tol": o.vc_tol,
               "worse_streak": o.worse_streak, "lam_increase": o.lam_increase,
               "lam_max_increases": o.lam_max_increases, "eta0": o.eta0, "eta_min": o.eta_min, "shrink": o.shrink,
               "s_guess": o.s_guess, "tz_guess": o.tz_guess, "m_wet": prob.m_wet, "m_dry": prob.m_dry,
               "g_norm": g_norm, "T_min": prob.T_min, "T_max": prob.T_max}
    arrays.update({"x_init": np.array(prob.x_init, float), "r_final": np.array(prob.r_final, float),
                   "v_final": np.array(prob.v_final, float)})
    settings = {k: v for k, v in o.conic_settings().items() if k != "generate_ruiz"}
    if o.conic_settings().get("generate_ruiz"):
        raise ExportError("qoco_custom.generate_ruiz = true is not exported (the C loop calls no Ruiz scaling)")
    plan = Plan(method=t.method.id, objective=t.objective_name, nodes=t.N, sizes=sizes, arrays=arrays,
                scalars=scalars, settings=settings, socs=list(socs),
                functions=[t.function("g_dyn"), jac_fun], qoco_folder=info.get("folder") or "",
                qoco_build={k: info.get(k) for k in ("generate_s", "compile_s", "reused")})
    if not plan.qoco_folder:
        raise ExportError("internal: the qoco-custom back-end did not report its build folder")
    check_assembly(plan, L, sub)
    return plan


def thrust_directions(plan: Plan, z) -> dict:
    """e_k = u_k / ||u_k|| (the body axis where u_k = 0), as `scvx.subproblem.reference_values` makes them."""
    out = {}
    ix_U = plan.sizes["ix_U"]
    for k in plan.arrays["control_sites"]:
        u = z[ix_U + k * NU: ix_U + (k + 1) * NU]
        nrm = float(np.linalg.norm(u))
        out[int(k)] = u / nrm if nrm > 0 else np.array([1.0, 0.0, 0.0])
    return out


def assemble(plan: Plan, jac_nz, c, lo, hi, lam, q_free, dirs) -> dict:
    """QOCO's arrays from the parameter values by the plan's maps: what the C program computes (the
    reference semantics `check_assembly` holds against the Python subproblem)."""
    a = plan.arrays
    Aeq, G = a["Aeq_base"].copy(), a["G_base"].copy()
    beq, h, q = a["beq_base"].copy(), a["h_base"].copy(), a["q_base"].copy()
    Aeq[a["jac_eq"]] = jac_nz[a["jac_src"]]
    beq[a["c_eq"]] = -c
    h[a["lo_h"]], h[a["hi_h"]] = -lo, hi
    q[a["lam_q1"]], q[a["lam_q2"]] = lam, lam
    q[a["qf_q"]] = q_free
    for i, k in enumerate(a["t_site"]):
        e = dirs[int(k)]
        G[a["t_g"][i]] = a["t_A0"][i] + (a["t_DA"][i, 0] * e[0] + a["t_DA"][i, 1] * e[1] + a["t_DA"][i, 2] * e[2])
    for i, k in enumerate(a["t_hsite"]):
        e = dirs[int(k)]
        h[a["t_h"][i]] = a["t_b0"][i] + (a["t_Db"][i, 0] * e[0] + a["t_Db"][i, 1] * e[1] + a["t_Db"][i, 2] * e[2])
    return {"P": a["P_const"].copy(), "Aeq": Aeq, "G": G, "c": q, "beq": beq, "h": h}


def check_assembly(plan: Plan, L, sub, seed: int = 0) -> None:
    """The maps against `ClarabelSubproblem.set` at random values: the same QOCO arrays, exactly."""
    rng = np.random.default_rng(seed)
    a, s = plan.arrays, plan.sizes
    nf, nd = s["n_free"], s["n_dyn"]
    z = rng.normal(size=s["n_z"])
    jac_nz = rng.normal(size=s["jac_nnz"])
    blocks = [np.zeros((b.rows.stop - b.rows.start, b.cols.size)) for b in L.lin.blocks]
    starts = np.array([b.rows.start for b in L.lin.blocks])
    for src, r, col in zip(a["jac_src"], a["jac_row"], a["jac_col"]):
        k = int(np.searchsorted(starts, r, side="right") - 1)
        b = L.lin.blocks[k]
        blocks[k][r - b.rows.start, int(np.searchsorted(b.cols, col))] = jac_nz[src]
    c, lam = rng.normal(size=nd), rng.uniform(1, 2, size=nd)
    lo, hi, q_free = rng.normal(size=nf), rng.normal(size=nf), rng.normal(size=nf)
    dirs = thrust_directions(plan, z)
    v = _values(L, nf, nd)
    v.update(J=blocks, c=[c[b.rows] for b in L.lin.blocks], thrust_dir=dirs, lam=lam, lo=lo, hi=hi, q_free=q_free,
             H_diag=a["H_diag"], zbar=z[L.free])
    sub.set(v)
    split = RowSplit(sub.A, s["p"])
    Aeq, G = split.values(sub.A.data)
    want = {"P": sub.P.data, "Aeq": Aeq, "G": G, "c": sub.q, "beq": sub.b[:s["p"]], "h": sub.b[s["p"]:]}
    got = assemble(plan, jac_nz, c, lo, hi, lam, q_free, dirs)
    for name in want:
        if not np.array_equal(np.asarray(want[name]), got[name]):
            bad = int(np.flatnonzero(np.asarray(want[name]) != got[name])[0])
            raise ExportError(f"internal: the index maps give {name}[{bad}] = {got[name][bad]!r}, the Python "
                              f"subproblem {want[name][bad]!r}")
