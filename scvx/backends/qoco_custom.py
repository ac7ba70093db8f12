"""qoco-custom: the subproblem solved by a QOCOGEN solver generated for its sparsity pattern.

QOCOGEN (qocogen.generate_solver) writes a QOCO interior-point solver specialised to one sparsity
pattern: the KKT factorization is unrolled into straight-line C (ldl.c), the data live in one statically
sized `Workspace` struct, no allocation happens at run time (the onboard style). This back-end

* maps Clarabel's form (min 1/2 x'Px + q'x, A x + s = b, s in {0}^p x R+^l x SOC...) to QOCO's
  (min 1/2 x'Px + c'x, A_eq x = b_eq on the first p rows, G x <=_C h on the rest);
* generates the solver once per pattern, compiles it with a small C shim of flat functions on one static
  Workspace into a shared library, and caches that build through `ocp.build_cache.cached_build`
  (keyed by the pattern, the code-shaping options, the qocogen version and the shim's version);
* loads the library with ctypes and, at every solve, writes the whole data and the settings into the
  workspace before calling the generated `qoco_custom_solve`.

Two back-ends on the same pattern in one process load the same file, and dlopen hands both the same
handle, i.e. the same static Workspace. That is safe because every solve rewrites all data and
settings first (under a per-library lock), so no instance ever solves with another one's values.

Duals: QOCO's Lagrangian is 1/2 x'Px + c'x + y'(A_eq x - b_eq) + z'(G x - h), so P x + c + A_eq'y + G'z = 0
and Clarabel's z over all rows of A is concat(y, z) with the same signs (checked numerically against
Clarabel in tests/test_qoco_custom.py).
"""
from __future__ import annotations

import contextlib
import ctypes
import hashlib
import importlib.metadata
import io
import threading
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sps

from ocp.build_cache import BuildError, build_facts, cached_build, compile_shared, compiler
from scvx.backends.base import ConicBackend, ConicResult, RowSplit, check_cones

KIND = "qoco-custom"
SHIM_VERSION = 1
NAME = "qoco_custom"  # the generator's name: the folder and the qoco_custom_* symbols
LIB = "libqoco_custom_shim.so"
# The unrolled factorization (ldl.c: one straight-line function, 6.4 MB of C for the 15-node rk4
# subproblem) is where the compiler's time goes. Measured on that subproblem (gcc 12, 2 shared cores):
# -O0 compiles in 35 s and solves in 16-36 ms; plain -O1 takes 571 s and 3.6 GB (-O2 is ~4x -O1 on
# 4 nodes); -O1 without the passes that walk the alias oracle over the whole function (FRE, DSE,
# dominator opts) compiles in 62 s and solves as fast as -O1 and -O2 (15 nodes: 5.5 ms; 4 nodes: 0.67 ms
# against 0.84 ms at -O1 and 0.69 ms at -O2). No -march=native: the cache may be shared between machines.
COMPILE_FLAGS = ("-O1", "-fno-tree-fre", "-fno-tree-dse", "-fno-dse", "-fno-tree-dominator-opts")
GENERATED_SOURCES = ("qoco_custom.c", "cone.c", "utils.c", "ldl.c", "kkt.c")

STATUS_NAMES = ("QOCO_CUSTOM_UNSOLVED", "QOCO_CUSTOM_SOLVED", "QOCO_CUSTOM_SOLVED_INACCURATE",
                "QOCO_CUSTOM_NUMERICAL_ERROR", "QOCO_CUSTOM_MAX_ITER")
# "solved inaccurately" counts as an answer, as Clarabel's AlmostSolved does in the Clarabel back-end:
# QOCO reports it only when its step length stalled and the reduced tolerances (abstol_inacc,
# reltol_inacc) hold.
OK_STATUSES = ("QOCO_CUSTOM_SOLVED", "QOCO_CUSTOM_SOLVED_INACCURATE")

INT_SETTINGS = ("max_iters", "bisect_iters", "ruiz_iters", "iter_ref_iters", "verbose")
FLOAT_SETTINGS = ("kkt_static_reg", "kkt_dynamic_reg", "abstol", "reltol", "abstol_inacc", "reltol_inacc")
CODE_OPTIONS = ("generate_ruiz",)
ALLOWED_SETTINGS = INT_SETTINGS + FLOAT_SETTINGS + CODE_OPTIONS

_BUILT_HERE: set = set()  # the build folders this process generated and compiled (bench's "built here")
_LOCKS: dict[str, threading.Lock] = {}  # one per library file: its static Workspace is shared
_LOCKS_GUARD = threading.Lock()

_SHIM = r"""/* transcription-judge: flat functions on one static QOCOGEN Workspace (shim version %(version)d). */
#include <string.h>
#include "qoco_custom.h"

#define QJ_N %(n)d
#define QJ_M %(m)d
#define QJ_P %(p)d
#define QJ_PNNZ %(Pnnz)d
#define QJ_ANNZ %(Annz)d
#define QJ_GNNZ %(Gnnz)d

#if QJ_ANNZ > 0
_Static_assert(sizeof(((Workspace*)0)->A) == QJ_ANNZ * sizeof(double), "A_eq size");
#endif
#if QJ_GNNZ > 0
_Static_assert(sizeof(((Workspace*)0)->G) == QJ_GNNZ * sizeof(double), "G size");
#endif
#if QJ_PNNZ > 0
_Static_assert(sizeof(((Workspace*)0)->P) == QJ_PNNZ * sizeof(double), "P size");
#endif

static Workspace work;

int qj_shim_version(void) { return %(version)d; }

/* n, m, p, l, nsoc, Pnnz as loaded, then the compiled A_eq and G sizes. */
void qj_sizes(int* out) {
   out[0] = work.n; out[1] = work.m; out[2] = work.p; out[3] = work.l; out[4] = work.nsoc;
   out[5] = work.Pnnz; out[6] = QJ_ANNZ; out[7] = QJ_GNNZ;
}

void qj_init(void) {
   set_default_settings(&work);
   load_data(&work);
}

/* iv: max_iters, bisect_iters, ruiz_iters, iter_ref_iters, verbose;
   dv: kkt_static_reg, kkt_dynamic_reg, abstol, reltol, abstol_inacc, reltol_inacc. */
void qj_get_settings(int* iv, double* dv) {
   iv[0] = work.settings.max_iters; iv[1] = work.settings.bisect_iters; iv[2] = work.settings.ruiz_iters;
   iv[3] = work.settings.iter_ref_iters; iv[4] = work.settings.verbose;
   dv[0] = work.settings.kkt_static_reg; dv[1] = work.settings.kkt_dynamic_reg;
   dv[2] = work.settings.abstol; dv[3] = work.settings.reltol;
   dv[4] = work.settings.abstol_inacc; dv[5] = work.settings.reltol_inacc;
}

void qj_set_settings(const int* iv, const double* dv) {
   work.settings.max_iters = iv[0]; work.settings.bisect_iters = iv[1]; work.settings.ruiz_iters = iv[2];
   work.settings.iter_ref_iters = iv[3]; work.settings.verbose = (unsigned char)iv[4];
   work.settings.kkt_static_reg = dv[0]; work.settings.kkt_dynamic_reg = dv[1];
   work.settings.abstol = dv[2]; work.settings.reltol = dv[3];
   work.settings.abstol_inacc = dv[4]; work.settings.reltol_inacc = dv[5];
}

/* NULL = unchanged. */
void qj_update(const double* P, const double* A, const double* G, const double* c, const double* b,
               const double* h) {
   if (P) update_P(&work, (double*)P);
   if (A) update_A(&work, (double*)A);
   if (G) update_G(&work, (double*)G);
   if (c) update_c(&work, (double*)c);
   if (b) update_b(&work, (double*)b);
   if (h) update_h(&work, (double*)h);
}

int qj_solve(void) {
   work.sol.iters = 0;  /* the generated solve leaves them as they were when it stops at its first check */
   work.sol.status = QOCO_CUSTOM_UNSOLVED;
   qoco_custom_solve(&work);
   return work.sol.status;
}

/* info: obj, pres, dres, gap. */
void qj_solution(double* x, double* s, double* y, double* z, int* iters, double* info) {
   if (QJ_N > 0) memcpy(x, work.sol.x, QJ_N * sizeof(double));
   if (QJ_M > 0) memcpy(s, work.sol.s, QJ_M * sizeof(double));
   if (QJ_P > 0) memcpy(y, work.sol.y, QJ_P * sizeof(double));
   if (QJ_M > 0) memcpy(z, work.sol.z, QJ_M * sizeof(double));
   *iters = work.sol.iters;
   info[0] = work.sol.obj; info[1] = work.sol.pres; info[2] = work.sol.dres; info[3] = work.sol.gap;
}
"""


def cone_list(cones) -> list:
    """[(kind, size), ...] from Clarabel's cone objects (ZeroConeT, NonnegativeConeT, SecondOrderConeT)
    or from (kind, size) tuples."""
    kinds = {"ZeroConeT": "zero", "NonnegativeConeT": "nonneg", "SecondOrderConeT": "soc"}
    out = []
    for c in cones:
        if isinstance(c, tuple):
            out.append((c[0], int(c[1])))
        elif type(c).__name__ in kinds:
            out.append((kinds[type(c).__name__], int(c.dim)))
        else:
            raise ValueError(f"cone {c!r} is none of {', '.join(kinds)}")
    return out


def _pattern_hash(*mats) -> str:
    h = hashlib.sha256()
    for M in mats:
        for arr in (M.indptr, M.indices):
            h.update(np.ascontiguousarray(arr, dtype=np.int64).tobytes())
        h.update(b"|")
    return h.hexdigest()[:32]


def _finite(name, arr) -> np.ndarray:
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise ValueError(f"qoco-custom: {name} has a non-finite value ({arr[bad]} at {bad}); not handed to the solver")
    return arr


def _check_settings(settings: dict) -> None:
    unknown = [k for k in settings if k not in ALLOWED_SETTINGS]
    if unknown:
        raise ValueError(f"unknown qoco-custom setting {unknown[0]!r} (allowed: {', '.join(ALLOWED_SETTINGS)})")


def _lock_for(path: str) -> threading.Lock:
    with _LOCKS_GUARD:
        return _LOCKS.setdefault(path, threading.Lock())


class QocoCustomBackend(ConicBackend):
    name = "qoco-custom"

    def __init__(self, build_root=None):
        self.build_root = Path(build_root) if build_root is not None else None
        self._lib = None
        self._info: dict = {}
        self.objective = None  # the generated solver's objective of the last solve (None when not ok)
        self.info: dict = {}   # obj, pres, dres, gap of the last solve

    # ---- set-up: pattern, build, load -------------------------------------------------------------------
    def setup(self, P, q, A, b, cones, settings: dict) -> None:
        settings = dict(settings or {})
        _check_settings(settings)
        ruiz = bool(settings.pop("generate_ruiz", False))
        if not ruiz and settings.get("ruiz_iters", 0):
            raise ValueError("qoco-custom: ruiz_iters > 0 needs generate_ruiz=True (no Ruiz code is generated otherwise)")
        p, l, socs = check_cones(cone_list(cones))
        P = sps.csc_matrix(P, dtype=np.float64, copy=True)
        A = sps.csc_matrix(A, dtype=np.float64, copy=True)
        n = A.shape[1]
        m_all = A.shape[0]
        m = m_all - p  # QOCO's m: the cone rows
        if P.shape != (n, n):
            raise ValueError(f"qoco-custom: P is {P.shape}, A has {n} columns")
        if p + l + sum(socs) != m_all:
            raise ValueError(f"qoco-custom: the cones cover {p + l + sum(socs)} rows, A has {m_all}")
        if m <= 0:
            raise ValueError("qoco-custom: no cone rows (QOCOGEN needs m > 0)")
        if p > n:  # the generated code keeps p-vectors in an n-buffer (xbuff)
            raise ValueError(f"qoco-custom: {p} equations exceed {n} variables (QOCOGEN needs p <= n)")
        if P.nnz and np.any(P.indices > np.repeat(np.arange(n), np.diff(P.indptr))):
            raise ValueError("qoco-custom: P must be upper triangular")
        if not P.has_sorted_indices:
            raise ValueError("qoco-custom: P needs sorted indices")
        q = _finite("q", q)
        b = _finite("b", b)
        _finite("P", P.data)
        _finite("A", A.data)
        if q.shape != (n,) or b.shape != (m_all,):
            raise ValueError(f"qoco-custom: q has {q.shape}, b has {b.shape}, expected ({n},), ({m_all},)")
        for k, v in settings.items():
            if not np.isfinite(float(v)):
                raise ValueError(f"qoco-custom: setting {k} = {v!r} is not finite")

        self._lib = None  # from here on this instance is set up anew (or not at all, if the build fails)
        split = RowSplit(A, p)
        self._split, self._n, self._m, self._p = split, n, m, p
        self._Pnnz, self._Annz = P.nnz, A.nnz
        Aeq, G = split.top, split.bottom
        key = {"pattern": _pattern_hash(P, Aeq, G), "n": n, "m": m, "p": p, "l": l, "soc": socs,
               "Pnnz": P.nnz, "Aeq_nnz": Aeq.nnz, "G_nnz": G.nnz, "generate_ruiz": ruiz,
               "qocogen": importlib.metadata.version("qocogen"), "shim": SHIM_VERSION,
               "cflags": list(COMPILE_FLAGS)}
        built = []

        def build(folder: Path) -> dict:
            built.append(True)
            return _build(folder, n, m, p, P, q, Aeq, b[:p], G, b[p:], l, socs, ruiz)

        folder = cached_build(KIND, key, build, root=self.build_root)
        if built:
            _BUILT_HERE.add(str(folder))
        self._load(folder / LIB, n, m, p, l, len(socs), P.nnz, Aeq.nnz, G.nnz)
        facts = build_facts(folder)
        # reused: this set-up found the build in the cache; built_in_process: this process made it (an
        # earlier set-up here, e.g. the SCP's first one, paid generate_s + compile_s)
        self._info = {"folder": str(folder), "reused": not built, "built_in_process": str(folder) in _BUILT_HERE,
                      "generate_s": facts.get("generate_s"),
                      "compile_s": facts.get("compile_s"), "compile_flags": facts.get("compile_flags"),
                      "generate_ruiz": ruiz, "n": n, "m": m, "p": p}

        iv = np.zeros(len(INT_SETTINGS), np.int32)
        dv = np.zeros(len(FLOAT_SETTINGS), np.float64)
        with self._lock:
            self._lib.qj_init()
            self._lib.qj_get_settings(iv.ctypes.data, dv.ctypes.data)
        for k, v in settings.items():  # after init: the generated defaults, then ours
            if k in INT_SETTINGS:
                iv[INT_SETTINGS.index(k)] = int(v)
            else:
                dv[FLOAT_SETTINGS.index(k)] = float(v)
        self._iv, self._dv = iv, dv
        self._x, self._s = np.zeros(n), np.zeros(m)
        self._y, self._z = np.zeros(p), np.zeros(m)
        self._P = np.array(P.data) if P.nnz else np.zeros(0)
        self._c = q.copy()
        self._Aeq, self._G = (np.ascontiguousarray(v) for v in split.values(A.data))
        self._beq, self._h = b[:p].copy(), b[p:].copy()

    def _load(self, path: Path, n, m, p, l, nsoc, Pnnz, Annz, Gnnz):
        lib = ctypes.CDLL(str(path))
        vp = ctypes.c_void_p
        lib.qj_shim_version.restype = ctypes.c_int
        lib.qj_sizes.argtypes = [vp]
        lib.qj_init.argtypes = []
        lib.qj_get_settings.argtypes = [vp, vp]
        lib.qj_set_settings.argtypes = [vp, vp]
        lib.qj_update.argtypes = [vp] * 6
        lib.qj_solve.argtypes = []
        lib.qj_solve.restype = ctypes.c_int
        lib.qj_solution.argtypes = [vp] * 6
        if lib.qj_shim_version() != SHIM_VERSION:
            raise BuildError(f"{path}: shim version {lib.qj_shim_version()}, expected {SHIM_VERSION}")
        self._lock = _lock_for(str(path))
        sizes = np.zeros(8, np.int32)
        with self._lock:
            lib.qj_init()
            lib.qj_sizes(sizes.ctypes.data)
        want = [n, m, p, l, nsoc, Pnnz, Annz, Gnnz]
        if sizes.tolist() != want:
            raise BuildError(f"{path}: sizes (n, m, p, l, nsoc, Pnnz, Annz, Gnnz) = {sizes.tolist()}, expected {want}")
        self._lib = lib

    def build_info(self) -> dict:
        """The build folder, its generation and compile seconds, and whether this set-up reused it."""
        return dict(self._info)

    # ---- values ------------------------------------------------------------------------------------------
    def update(self, P_data, q, A_data, b) -> None:
        if self._lib is None:
            raise RuntimeError("qoco-custom: update before setup")
        if P_data is not None:
            P_data = _finite("P data", P_data)
            if P_data.shape != (self._Pnnz,):
                raise ValueError(f"qoco-custom: P data has {P_data.shape}, the pattern {self._Pnnz} entries")
        q = _finite("q", q)
        A_data = _finite("A data", A_data)
        b = _finite("b", b)
        if q.shape != (self._n,) or A_data.shape != (self._Annz,) or b.shape != (self._m + self._p,):
            raise ValueError(f"qoco-custom: q {q.shape}, A data {A_data.shape}, b {b.shape} do not match the "
                             f"pattern ({self._n}, {self._Annz}, {self._m + self._p})")
        if P_data is not None and self._Pnnz:
            self._P = P_data.copy()
        self._c = q.copy()
        self._Aeq, self._G = (np.ascontiguousarray(v) for v in self._split.values(A_data))
        self._beq, self._h = b[:self._p].copy(), b[self._p:].copy()

    # ---- solve -------------------------------------------------------------------------------------------
    def solve(self) -> ConicResult:
        if self._lib is None:
            raise RuntimeError("qoco-custom: solve before setup")
        lib, iters, info = self._lib, np.zeros(1, np.int32), np.zeros(4)
        data = (self._P, self._Aeq, self._G, self._c, self._beq, self._h)
        ptrs = [a.ctypes.data if a.size else None for a in data]
        with self._lock:  # everything this instance solves with, written before the solve
            lib.qj_set_settings(self._iv.ctypes.data, self._dv.ctypes.data)
            lib.qj_update(*ptrs)
            t0 = time.perf_counter()
            code = lib.qj_solve()
            solve_s = time.perf_counter() - t0
            lib.qj_solution(self._x.ctypes.data, self._s.ctypes.data, self._y.ctypes.data, self._z.ctypes.data,
                            iters.ctypes.data, info.ctypes.data)
        status = STATUS_NAMES[code] if 0 <= code < len(STATUS_NAMES) else f"QOCO_CUSTOM_STATUS_{code}"
        ok = status in OK_STATUSES and bool(np.all(np.isfinite(self._x)) and np.all(np.isfinite(self._z)))
        self.info = dict(zip(("obj", "pres", "dres", "gap"), map(float, info)))
        self.objective = self.info["obj"] if ok else None
        # infeasible is always False: QOCO (and the code QOCOGEN writes) has no infeasibility certificate;
        # an infeasible subproblem ends as max-iterations or numerical error.
        return ConicResult(status=status, ok=ok, infeasible=False,
                           x=self._x.copy() if ok else None,
                           z=np.concatenate([self._y, self._z]) if ok else None,
                           iterations=int(iters[0]), solve_s=solve_s)


def _build(folder: Path, n, m, p, P, c, Aeq, beq, G, h, l, socs, ruiz) -> dict:
    """Generate the solver into folder/qoco_custom, write the shim, compile both into folder/LIB."""
    compiler()  # no compiler: say so now, not after minutes of generation
    try:
        import qocogen
    except ImportError as e:
        raise BuildError(f"QOCOGEN is not installed ({e}); pip install qocogen") from None
    # copies: the generator bumps zeros to 1e-16 in what it is given (so explicit zeros stay structure)
    P_ = sps.csc_matrix(P, copy=True) if P.nnz else None
    A_ = sps.csc_matrix(Aeq, copy=True) if p else None
    G_ = sps.csc_matrix(G, copy=True)
    t0 = time.perf_counter()
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            qocogen.generate_solver(n, m, p, P_, np.array(c, float), A_, np.array(beq, float) if p else None,
                                    G_, np.array(h, float), l, len(socs), np.array(socs, np.int32),
                                    output_dir=str(folder), name=NAME, generate_ruiz=ruiz)
    except Exception as e:  # noqa: BLE001 - any generator failure is a build failure, said in one line
        msg = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise BuildError(f"QOCOGEN failed on n={n}, m={m}, p={p}: {type(e).__name__}: {msg[:300]}") from None
    generate_s = time.perf_counter() - t0
    src = folder / NAME
    shim = src / "qj_shim.c"
    shim.write_text(_SHIM % {"version": SHIM_VERSION, "n": n, "m": m, "p": p, "Pnnz": P.nnz,
                             "Annz": Aeq.nnz if p else 0, "Gnnz": G.nnz})
    sources = [src / s for s in GENERATED_SOURCES] + [shim]
    compile_s = compile_shared(sources, folder / LIB, include_dirs=[src], flags=COMPILE_FLAGS)
    ldl_lines = sum(1 for _ in open(src / "ldl.c"))
    return {"generate_s": generate_s, "compile_s": compile_s, "compile_flags": list(COMPILE_FLAGS),
            "ldl_c_lines": ldl_lines, "n": n, "m": m, "p": p, "l": l, "soc": socs, "generate_ruiz": ruiz}

