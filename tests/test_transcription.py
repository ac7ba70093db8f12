"""ocp.transcription: variable counts (paper Table I), NaN-free derivatives, row layout, boundary conditions as
bounds, path-constraint sites, objectives, footprints, lifting equivalence, packing and argument errors."""
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

import ocp
from compare.judge.replay import through_map
from ocp import methods as M
from ocp.constraints import PATH_CONSTRAINTS
from ocp.problem import IQ, IR, IV, IW, NU, NX
from ocp.transcription import LIFTINGS, OBJECTIVES, Transcription, variable_count

ALL = M.ALL_IDS
EXPLICIT = ("rk38", "rk4", "dopri5", "rk6", "dop853")
AFFINE = ("trapezoidal", "avf2", "avf3", "gl1")  # A = c b^T: stages are affine in (x_k, x_end)
MINIMAL = ("trbdf2", "gl2", "lobatto3a", "gl3")
# Variants (minimal lifting, projection) are built for these; the costly explicit schemes (dopri5, rk6,
# dop853) go through the same explicit code path as rk38 and rk4, so they are represented by those two.
CHEAP = tuple(m for m in ALL if m not in ("dopri5", "rk6", "dop853"))
# (scheme, lifting) pairs that differ: "minimal" only changes the four partly lifted implicit schemes
LIFTING_CASES = [(m, "paper") for m in CHEAP] + [(m, "minimal") for m in MINIMAL]
N, K = 15, 14
BASE = N * NX + K * NU + 1  # 253

# Paper Table I variable counts
PAPER_VARS = dict(bdf4=253, bdf6=253, trapezoidal=253, rk38=253, rk4=253, dopri5=253, rk6=253, avf2=253,
                  avf3=253, gl1=253, trbdf2=449, gl2=645, lobatto3a=841, gl3=841, dop853=253)
MINIMAL_VARS = {**PAPER_VARS, "trbdf2": 253, "lobatto3a": 253, "gl2": 449, "gl3": 645}


def _projection_extra(mid, lifting):
    """Per interval, from the docstring rule: the unprojected end value is lifted exactly where the map is
    implicit in its own end value (a stage equals, or is affine in, x_end, or is eliminated through it)."""
    if mid in ("bdf4", "bdf6"):
        k = M.get(mid).k
        return [0] * (k - 1) + [NX] * (K - (k - 1))  # startup intervals are explicit RK
    if mid in EXPLICIT:
        return [0] * K
    if mid in AFFINE or mid == "trbdf2":  # trbdf2's third stage is x_end
        return [NX] * K
    # gl2, gl3, lobatto3a: with every stage lifted, x_end = x_k + h sum b_i K_i is explicit; the minimal
    # lifting eliminates a stage through x_end, so the end value enters implicitly
    return [NX] * K if lifting == "minimal" else [0] * K


@pytest.fixture(scope="module")
def p():
    return ocp.load_problem()


DEFAULTS = dict(lifting="paper", project_quaternion=False, objective="min-fuel")


def _key(mid, kw):
    return (mid, tuple(sorted({**DEFAULTS, **kw}.items())))


@pytest.fixture(scope="module")
def trans(p):
    """Transcriptions built once per module (keyed with the defaults filled in)."""
    cache = {}

    def get(mid, **kw):
        key = _key(mid, kw)
        if key not in cache:
            cache[key] = Transcription(p, mid, **kw)
        return cache[key]

    return get


@pytest.fixture(scope="module")
def guess(p):
    return ocp.straight_line_guess(p, 5.0)


# --- (a) variable counts ----------------------------------------------------------------------------
def test_base_count():
    assert BASE == 253


@pytest.mark.parametrize("mid", ALL)
def test_paper_and_minimal_variable_counts(trans, mid):
    tr = trans(mid)
    assert tr.n_z == PAPER_VARS[mid]
    assert sum(tr.lift_per_interval) == tr.n_z - BASE
    if mid in CHEAP:  # for explicit RK and BDF the lifting option is inert; building all is slow
        trm = trans(mid, lifting="minimal")
        assert trm.n_z == MINIMAL_VARS[mid]
        assert trm.lift_per_interval == [(MINIMAL_VARS[mid] - BASE) // K] * K
    assert tr.describe()["vars"] == tr.n_z and tr.describe()["lifting"] == "paper"
    assert variable_count(mid, tr.N) == tr.n_z  # the count the store checks stored answers by, no build


@pytest.mark.parametrize("mid, lifting", LIFTING_CASES)
def test_projection_adds_the_unprojected_end_where_the_map_is_implicit_in_it(trans, mid, lifting):
    base = trans(mid, lifting=lifting)
    proj = trans(mid, lifting=lifting, project_quaternion=True)
    extra = _projection_extra(mid, lifting)
    assert [a - b for a, b in zip(proj.lift_per_interval, base.lift_per_interval)] == extra
    assert proj.n_z == base.n_z + sum(extra)
    assert variable_count(mid, proj.N, lifting, True) == proj.n_z
    assert proj.describe()["project_quaternion"] is True


def test_projection_totals(trans):
    assert trans("bdf4", project_quaternion=True).n_z == 253 + 11 * NX
    assert trans("bdf6", project_quaternion=True).n_z == 253 + 9 * NX
    assert trans("gl1", project_quaternion=True).n_z == 253 + K * NX
    assert trans("rk4", project_quaternion=True).n_z == 253
    assert trans("gl3", project_quaternion=True).n_z == 841


# --- (b) no NaN / inf in anything a solver evaluates --------------------------------------------------
def _touchdown_like(p, guess):
    X, U, s = guess
    X = X.copy()
    X[-1, IR] = 0.0
    X[-1, IV] = [-0.1, 0.0, 0.0]
    X[-1, IQ] = [0.0, 0.0, 0.0, 1.0]
    X[-1, IW] = 0.0
    X[7, IR] = 0.0                      # an interior node at the landing site, upright, not rotating
    X[7, IQ] = [0.0, 0.0, 0.0, 1.0]
    X[7, IW] = 0.0
    return X, U, s


@pytest.fixture(scope="module")
def hessians(trans):
    cache = {}

    def get(mid, **kw):
        key = _key(mid, kw)
        if key not in cache:
            tr = trans(mid, **kw)
            lam = ca.SX.sym("lam", tr.g.shape[0])
            H = ca.hessian(tr.f + ca.dot(lam, tr.g), tr.z)[0]
            cache[key] = (H, ca.Function("H", [tr.z, lam], [H]))
        return cache[key]

    return get


def _all_finite(dm):
    a = dm.full() if hasattr(dm, "full") else np.asarray(dm)
    return bool(np.all(np.isfinite(a)))


@pytest.mark.parametrize("mid", ALL)
def test_derivatives_are_finite_at_guess_and_touchdown(p, trans, hessians, guess, mid):
    tr = trans(mid)
    _, Hf = hessians(mid)
    rng = np.random.default_rng(sum(map(ord, mid)))
    points = {"guess": tr.pack(*guess), "touchdown": tr.pack(*_touchdown_like(p, guess))}
    for label, z in points.items():
        assert np.all(np.isfinite(z))
        for name in ("g", "jac_g", "grad_f", "f"):
            assert _all_finite(tr.function(name)(z)), (mid, label, name)
        lam = rng.normal(size=tr.g.shape[0])
        assert _all_finite(Hf(z, lam)), (mid, label, "hess_lag")


@pytest.mark.parametrize("mid, lifting", [("bdf4", "paper"), ("gl1", "paper"), ("trbdf2", "paper"),
                                          ("gl2", "paper"), ("lobatto3a", "paper"), ("trbdf2", "minimal"),
                                          ("gl2", "minimal"), ("lobatto3a", "minimal"), ("gl3", "minimal")])
def test_projected_and_minimal_variants_are_finite_too(p, trans, guess, mid, lifting):
    tr = trans(mid, lifting=lifting, project_quaternion=True)
    z = tr.pack(*_touchdown_like(p, guess))
    for name in ("g", "jac_g", "grad_f"):
        assert _all_finite(tr.function(name)(z)), (mid, lifting, name)


# --- (c) dynamics rows per interval ----------------------------------------------------------------
PARTITION_CASES = ([(m, "paper", False) for m in ALL] + [(m, "minimal", False) for m in MINIMAL]
                   + [(m, lift, True) for m, lift in LIFTING_CASES])


@pytest.mark.parametrize("mid, lifting, proj", PARTITION_CASES)
def test_dynamics_rows_partition_by_interval(trans, mid, lifting, proj):
    tr = trans(mid, lifting=lifting, project_quaternion=proj)
    assert len(tr.dyn_slices) == tr.K == K
    row = 0
    for k, sl in enumerate(tr.dyn_slices):
        assert sl.start == row and sl.step in (None, 1)
        size = sl.stop - sl.start
        # one defect (14) plus one 14-vector equation per lifted vector: square per interval
        assert size == NX + tr.lift_per_interval[k]
        assert tr.lift_per_interval[k] % NX == 0
        row = sl.stop
    assert row == tr.n_dyn
    assert tr.g.shape[0] == tr.n_dyn + tr.n_path
    assert np.all(tr.lbg[: tr.n_dyn] == 0) and np.all(tr.ubg[: tr.n_dyn] == 0)


@pytest.mark.parametrize("mid", ["bdf4", "bdf6", "rk4", "gl1", "trbdf2", "gl3"])
def test_dynamics_rows_of_an_interval_touch_only_that_interval(trans, mid):
    """SCvx linearizes one interval at a time: block k depends on x_k, x_{k+1}, u_k, s and Y_k only
    (a k-step BDF also on the k-1 nodes before)."""
    tr = trans(mid)
    J = ca.jacobian(tr.g[: tr.n_dyn], tr.z).sparsity()
    rows, cols = np.array(J.get_triplet()[0]), np.array(J.get_triplet()[1])
    offs = np.concatenate([[0], np.cumsum(tr.lift_per_interval)]).astype(int)
    m = tr.method
    for k, sl in enumerate(tr.dyn_slices):
        back = (m.k - 1) if (isinstance(m, M.BDF) and tr.plans[k] == "bdf") else 0
        allowed = set(range((k - back) * NX, (k + 2) * NX))
        allowed |= set(range(tr.ix_U + k * NU, tr.ix_U + (k + 1) * NU)) | {tr.ix_s}
        allowed |= set(range(tr.ix_Y + offs[k], tr.ix_Y + offs[k + 1]))
        used = set(cols[(rows >= sl.start) & (rows < sl.stop)].tolist())
        assert used <= allowed, (mid, k, sorted(used - allowed))
        # and it does depend on both end nodes, its control and s
        assert {k * NX + 1, (k + 1) * NX + 1, tr.ix_U + k * NU, tr.ix_s} <= used


# --- (d) boundary conditions as variable bounds; path-constraint sites ------------------------------
EXPECTED_SITES = {
    "dry_mass": list(range(1, N)),         # m fixed at node 0 only (a bound, not a row)
    "glide_slope": list(range(1, N - 1)),  # r fixed at both ends
    "tilt": list(range(1, N - 1)),         # q1, q2 fixed at both ends
    "angular_rate": list(range(1, N)),     # omega_x is not fixed at the last node
    "thrust_max": list(range(K)),
    "gimbal": list(range(K)),
    "speed": list(range(1, N - 1)),        # v fixed at both ends
    "thrust_min": list(range(K)),
    "time_max": [0],
    "time_min": [0],
}


def _check_bounds(tr, p):
    lbz, ubz = tr.lbz, tr.ubz
    assert lbz.shape == ubz.shape == (tr.n_z,)
    # initial state fully fixed
    assert np.array_equal(lbz[:NX], np.array(p.x_init)) and np.array_equal(ubz[:NX], np.array(p.x_init))
    last = (N - 1) * NX
    fixed_last = {1: 0.0, 2: 0.0, 3: 0.0, 4: -0.1, 5: 0.0, 6: 0.0, 7: 0.0, 8: 0.0, 9: 0.0, 12: 0.0, 13: 0.0}
    for i in range(NX):
        lo, hi = lbz[last + i], ubz[last + i]
        if i in fixed_last:
            assert lo == hi == fixed_last[i], (tr.method.id, i)
        elif i == 0:
            assert lo == p.m_dry and hi == np.inf  # mass free, above dry mass
        else:  # q4 (10) and omega_x (11): free
            assert i in (10, 11) and lo == -np.inf and hi == np.inf, (tr.method.id, i, lo, hi)
    # interior nodes: only m >= m_dry
    for k in range(1, N - 1):
        assert lbz[k * NX] == p.m_dry and ubz[k * NX] == np.inf
        assert np.all(lbz[k * NX + 1:(k + 1) * NX] == -np.inf) and np.all(ubz[k * NX + 1:(k + 1) * NX] == np.inf)
    # controls and lifted vectors unbounded, s in [s_min, s_max]
    assert np.all(lbz[tr.ix_U:tr.ix_s] == -np.inf) and np.all(ubz[tr.ix_U:tr.ix_s] == np.inf)
    assert lbz[tr.ix_s] == 1.0 and ubz[tr.ix_s] == 20.0
    assert np.all(lbz[tr.ix_Y:] == -np.inf) and np.all(ubz[tr.ix_Y:] == np.inf)
    assert int(np.sum(lbz == ubz)) == NX + len(fixed_last)


@pytest.mark.parametrize("mid", ALL)
def test_boundary_conditions_are_variable_bounds(p, trans, mid):
    assert p.roll_uncontrolled and 11 not in p.fixed_terminal() and 10 not in p.fixed_terminal()
    _check_bounds(trans(mid), p)


@pytest.mark.parametrize("mid", ALL)
def test_path_constraint_sites(trans, mid):
    tr = trans(mid)
    got = {}
    for con, k in tr.path_sites:
        got.setdefault(con.name, []).append(k)
    assert got == EXPECTED_SITES
    # rows: bounds (dry mass, time) are not rows; glide slope and gimbal have two rows each
    n_rows = 2 * 13 + 13 + 14 + 14 + 2 * 14 + 13 + 14
    assert tr.n_path == n_rows == 122
    lbg, ubg = tr.lbg[tr.n_dyn:], tr.ubg[tr.n_dyn:]
    assert np.all(lbg <= ubg) and not np.any(np.isnan(lbg)) and not np.any(np.isnan(ubg))


def test_path_rows_are_the_constraint_rows_at_their_sites(p, trans, guess):
    tr = trans("rk4")
    z = tr.pack(*guess)
    g = tr.function("g")(z).full().ravel()[tr.n_dyn:]
    X, U, s = tr.unpack(z)["X"], tr.unpack(z)["U"], tr.unpack(z)["s"]
    expected, lo, hi = [], [], []
    for con, k in tr.path_sites:
        if con.bound_index is not None:
            continue
        x = X[k] if con.where == "node" else None
        u = U[k] if con.where == "control" else None
        for expr, a, b in con.casadi(x, u, s, p):
            expected.append(float(expr))
            lo.append(a)
            hi.append(b)
    assert np.allclose(g, expected, rtol=1e-14, atol=1e-14)
    assert np.array_equal(tr.lbg[tr.n_dyn:], lo) and np.array_equal(tr.ubg[tr.n_dyn:], hi)


def test_terminal_variants(p):
    # full attitude: q4 fixed too; a non-zero final roll rate: omega_x fixed and angular rate omitted there
    tr = Transcription(replace(p, terminal_attitude="full"), "gl1")
    assert tr.lbz[(N - 1) * NX + 10] == tr.ubz[(N - 1) * NX + 10] == 1.0
    assert tr.lbz[(N - 1) * NX + 11] == -np.inf
    tr = Transcription(replace(p, omega_final=(0.1, 0.0, 0.0)), "gl1")
    assert tr.lbz[(N - 1) * NX + 11] == tr.ubz[(N - 1) * NX + 11] == 0.1
    assert (N - 1) not in [k for c, k in tr.path_sites if c.name == "angular_rate"]
    # a roll-controlled vehicle (thrust point off the axis): omega_x is fixed at touchdown
    tr = Transcription(replace(p, r_TB=(-0.25, 0.01, 0.0)), "gl1")
    assert tr.lbz[(N - 1) * NX + 11] == tr.ubz[(N - 1) * NX + 11] == 0.0


def test_boundary_values_violating_an_omitted_constraint_are_rejected(p):
    with pytest.raises(ValueError, match="speed"):
        Transcription(replace(p, v_final=(-4.0, 0.0, 0.0)), "gl1")


# --- (e) objectives --------------------------------------------------------------------------------
def test_objectives(p):
    rng = np.random.default_rng(0)
    trs = {o: Transcription(p, "gl1", objective=o) for o in OBJECTIVES}
    assert set(OBJECTIVES) == {"min-fuel", "max-fuel", "feasibility"}
    for _ in range(5):
        z = rng.normal(size=trs["min-fuel"].n_z)
        m_N = z[(N - 1) * NX]
        assert float(trs["min-fuel"].function("f")(z)) == -m_N
        assert float(trs["max-fuel"].function("f")(z)) == m_N
        assert float(trs["feasibility"].function("f")(z)) == 0.0
        grad = trs["min-fuel"].function("grad_f")(z).full().ravel()
        e = np.zeros_like(grad)
        e[(N - 1) * NX] = -1.0
        assert np.array_equal(grad, e)
    assert Transcription(p, "gl1").objective_name == "min-fuel"  # default


# --- (f) footprint -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def footprints(p, trans):
    """Transcription(p, mid).footprint(), for Table I's schemes through compare.report's per-process cache
    (the Hessian structure is the costly part, and in a full run the `methods` command's test has filled
    it); dop853, which that table leaves out, from this module's own transcription."""
    from compare.report import footprint

    cache = {}

    def get(mid):
        if mid not in cache:  # report.footprint's lru_cache keys by the arguments as given: "paper" as `methods` passes it
            cache[mid] = footprint(p, mid, "paper") if mid in M.TABLE_ORDER else trans(mid).footprint()
        return cache[mid]

    return get


@pytest.mark.parametrize("mid", ["bdf4", "trapezoidal", "gl1", "trbdf2", "lobatto3a", "rk4"])
def test_footprint_counts(trans, hessians, footprints, guess, mid):
    tr = trans(mid)
    fp = footprints(mid)
    assert fp["vars"] == tr.n_z
    assert fp["constraints"] == tr.g.shape[0]
    J = ca.jacobian(tr.g, tr.z)
    assert fp["jac_nnz"] == J.nnz()
    H, _ = hessians(mid)
    assert fp["hess_nnz_lower"] == ca.tril(H).nnz()
    # lower triangle of a symmetric pattern: (nnz + diagonal) / 2
    diag = sum(1 for r, c in zip(*H.sparsity().get_triplet()) if r == c)
    assert fp["hess_nnz_lower"] == (H.nnz() + diag) // 2 == (fp["hess_nnz_full"] + diag) // 2
    assert fp["nnz"] == fp["jac_nnz"] + fp["hess_nnz_lower"]
    # numerically, a generic point has no more non-zeros than the structure (and not many fewer)
    rng = np.random.default_rng(4)
    X = rng.normal(size=(N, NX))
    X[:, 0] = rng.uniform(1.0, 2.0, N)
    Jnum = tr.function("jac_g")(tr.pack(X, rng.normal(size=(K, NU)), 4.0, rng.normal(size=tr.n_z - BASE))).full()
    nz = int(np.count_nonzero(Jnum))
    assert 0.9 * fp["jac_nnz"] < nz <= fp["jac_nnz"]
    # free variables are those not fixed by bounds
    assert fp["free_vars"] == tr.n_z - int(np.sum(tr.lbz == tr.ubz))


def test_explicit_schemes_share_one_footprint(footprints):
    fps = {mid: footprints(mid) for mid in EXPLICIT}
    first = fps["rk4"]
    for mid, fp in fps.items():
        assert fp == first, (mid, fp, first)
    # and an implicit one differs (its Hessian couples both nodes of an interval)
    assert footprints("gl1") != first


# --- (g) paper and minimal liftings define the same map ---------------------------------------------
@pytest.mark.parametrize("mid", MINIMAL)
def test_paper_and_minimal_liftings_give_the_same_map(trans, guess, mid):
    X0, U, s = guess
    U = U.copy()
    k = np.arange(K)
    U[:, 1] = 0.2 * np.sin(2 * np.pi * k / K)  # lateral thrust: rotation about two axes
    U[:, 2] = 0.1 * np.cos(2 * np.pi * k / K)
    trp, trm = trans(mid), trans(mid, lifting="minimal")
    assert trm.n_z < trp.n_z
    rp, rm = through_map(trp, U, s), through_map(trm, U, s)
    assert rp.converged and rm.converged
    assert np.max(np.abs(rp.X_nodes - rm.X_nodes)) <= 1e-10
    assert np.max(np.abs(rp.X_nodes[-1] - X0[0])) > 1.0  # it moved
    # the paper solution satisfies the minimal transcription's dynamics (its lifted stages carried over)
    kinds_p, kinds_m = trp.stage_plan.kind, trm.stage_plan.kind
    lifted_p = [i for i, kd in enumerate(kinds_p) if kd == "lifted"]
    lifted_m = [i for i, kd in enumerate(kinds_m) if kd == "lifted"]
    Yp = rp.Y.reshape(K, len(lifted_p), NX)
    Ym = np.stack([Yp[:, lifted_p.index(i)] for i in lifted_m], axis=1) if lifted_m else np.zeros((K, 0, NX))
    zm = trm.pack(rp.X_nodes, U, s, Ym.reshape(-1))
    gm = trm.function("g_dyn")(zm).full().ravel()
    assert np.max(np.abs(gm)) <= 1e-10
    # ... and a perturbed point does not
    X_bad = rp.X_nodes.copy()
    X_bad[5, 1] += 1e-4
    assert np.max(np.abs(trm.function("g_dyn")(trm.pack(X_bad, U, s, Ym.reshape(-1))).full())) > 1e-6


# --- (h) packing -----------------------------------------------------------------------------------
@pytest.mark.parametrize("mid", ["rk4", "trbdf2", "gl3", "bdf4"])
def test_pack_unpack_round_trip(trans, mid):
    tr = trans(mid)
    rng = np.random.default_rng(1)
    X, U, s = rng.normal(size=(N, NX)), rng.normal(size=(K, NU)), 3.7
    Y = rng.normal(size=tr.n_z - BASE)
    z = tr.pack(X, U, s, Y)
    assert z.shape == (tr.n_z,)
    d = tr.unpack(z)
    assert np.array_equal(d["X"], X) and np.array_equal(d["U"], U) and d["s"] == s and np.array_equal(d["Y"], Y)
    assert np.array_equal(tr.pack(d["X"], d["U"], d["s"], d["Y"]), z)
    # layout: X row-major first, then U, s, Y
    assert z[3 * NX + 5] == X[3, 5] and z[tr.ix_U + 2 * NU + 1] == U[2, 1] and z[tr.ix_s] == s
    # default Y: the stage guess between the nodes
    z0 = tr.pack(X, U, s)
    assert np.array_equal(tr.unpack(z0)["Y"], tr.stage_guess(X))
    if mid == "trbdf2":  # stage 2 at c = 2 - sqrt(2)
        c = 2 - np.sqrt(2)
        assert np.allclose(tr.unpack(z0)["Y"][:NX], (1 - c) * X[0] + c * X[1], atol=1e-15)


def test_pack_rejects_wrong_shapes(trans):
    tr = trans("trbdf2")
    X, U = np.zeros((N, NX)), np.zeros((K, NU))
    with pytest.raises(ValueError, match=r"expected X \(15, 14\)"):
        tr.pack(np.zeros((N - 1, NX)), U, 1.0)
    with pytest.raises(ValueError, match=r"U \(14, 3\)"):
        tr.pack(X, np.zeros((K, 2)), 1.0)
    with pytest.raises(ValueError, match="expected X"):
        tr.pack(X.ravel(), U, 1.0)
    with pytest.raises(ValueError, match=f"needs {tr.n_z}"):
        tr.pack(X, U, 1.0, np.zeros(3))


# --- (i) argument errors ---------------------------------------------------------------------------
def test_bad_arguments(p):
    with pytest.raises(ValueError) as e:
        Transcription(p, "rk4", lifting="bogus")
    assert "bogus" in str(e.value) and all(v in str(e.value) for v in ("paper", "minimal"))
    with pytest.raises(ValueError) as e:
        Transcription(p, "rk4", objective="bogus")
    assert "bogus" in str(e.value) and all(v in str(e.value) for v in OBJECTIVES)
    with pytest.raises(ValueError) as e:
        Transcription(p, "rk9")
    msg = str(e.value)
    assert "rk9" in msg and all(mid in msg for mid in ALL)
