"""CasADi Functions run as generated C: generated once, compiled with the system compiler, cached, loaded.

One mechanism for every family that wants a CasADi Function at compiled speed (SCvx's linearization, its
second-order model's Hessian blocks and the Newton polish's KKT functions today; the NLP families can hand
theirs to the same `compiled`):

* `compiled(fun)` returns a Function with the same inputs, outputs and sparsity as `fun` that runs the C
  CasADi generates for it (`CodeGenerator`, no header), built into a shared library by
  `ocp.build_cache.compile_shared` and loaded with `casadi.external`;
* the build is cached by `ocp.build_cache.cached_build` (kind "casadi") under a key of what shapes the
  library: a hash of `fun.serialize()` (the expression graph, its constants included, and the name), the
  CasADi version, the compile flags and the platform. A changed expression (another scheme, objective,
  grid or problem constant) is another folder; the same one is reused across processes and checkouts;
* an in-process memo (by root and key) loads each library once, however many call sites ask for it;
* no compiler, a generator failure, a compile error or a library that does not load is a `BuildError`
  (one line); there is no silent fall-back to the uncompiled Function.

The compile flags: -O1 (`DEFAULT_FLAGS`; $TJUDGE_CASADI_CFLAGS overrides them). The generated code is one
straight-line C function per Function, one statement per SX instruction, so the compile is long and the
library large. Measured with gcc 12 on rk4's Jacobian of g_dyn (179k instructions, 4.2 MB of C; 2-core
machine, loaded): -O0 9-10 s, -O1 26-30 s, -O2 36-52 s, -O3 74 s to compile; at -O0 / -O1 / -O2
0.25 / 0.11 / 0.10 ms per call with its code in cache (CasADi's SX virtual machine: 1.36 ms). Out of cache, as in a
solve, a call is bound by fetching the code: -O0 doubles it (4.3 MB against 1.9 MB of machine code) and
its calls cost 1.5 ms cold, no better than the virtual machine (1.0 ms), against 0.4 ms at -O1. -O2 and
-O3 buy <15 % over -O1 for up to 2.5x its compile time; -Os compiles slower and is 6 % smaller. Hence
-O1 for every function; -O0 only where a third of the compile time matters more than the speed.

`Buffered` calls a Function (compiled or not) through its buffer: numpy arrays in and out, no DM built.
"""
from __future__ import annotations

import hashlib
import os
import platform
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import casadi as ca
import numpy as np

from .build_cache import BuildError, build_facts, cache_root, cached_build, compile_shared, compiler, digest

KIND = "casadi"
# Bump when the way a Function is generated or built here changes (the key then names other folders).
FORMAT = 1
DEFAULT_FLAGS = ("-O1",)
# Compile flags for every generated function instead of DEFAULT_FLAGS, space-separated ("-O0": a third of
# the compile time, see the module docstring for what it costs at run time).
FLAGS_ENV = "TJUDGE_CASADI_CFLAGS"

_MEMO: dict = {}
_LOCK = threading.Lock()


def default_flags() -> tuple:
    """The compile flags: $TJUDGE_CASADI_CFLAGS when set, else DEFAULT_FLAGS."""
    env = os.environ.get(FLAGS_ENV, "").split()
    return tuple(env) if env else DEFAULT_FLAGS


def build_key(fun: ca.Function, flags) -> dict:
    """The cache key of fun's library built with flags."""
    text = fun.serialize()
    return {"function": hashlib.sha256(text.encode() if isinstance(text, str) else bytes(text)).hexdigest(),
            "name": fun.name(), "casadi": ca.__version__, "flags": list(flags), "format": FORMAT,
            "platform": f"{platform.system()}-{platform.machine()}"}


def _library(folder: Path, fun: ca.Function) -> Path:
    return Path(folder) / f"{fun.name()}.so"


def _build(fun: ca.Function, flags, folder: Path) -> dict:
    cc = compiler()  # before generating anything: a missing compiler is the first thing said
    name = fun.name()
    t0 = time.perf_counter()
    try:
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        gen.add(fun)
        gen.generate(str(folder) + "/")
    except Exception as e:  # noqa: BLE001 - a generator failure is a build failure, said in one line
        msg = (str(e).strip().splitlines() or [type(e).__name__])[-1]
        raise BuildError(f"generating C for CasADi function '{name}' failed: {msg[:300]}") from None
    generate_s = time.perf_counter() - t0
    source = Path(folder) / f"{name}.c"
    size = source.stat().st_size
    compile_s = compile_shared([source], _library(folder, fun), flags=flags)
    source.unlink()  # regenerated from the function whenever it is wanted; the library is what is kept
    return {"name": name, "instructions": int(fun.n_instructions()), "source_bytes": size,
            "generate_s": generate_s, "compile_s": compile_s, "compile_flags": list(flags), "compiler": cc}


def compiled(fun: ca.Function, root=None, flags=None) -> ca.Function:
    """fun as a Function running its generated C (same inputs, outputs, sparsity and values).

    root: the build cache's root (default `ocp.build_cache.cache_root()`); flags: the compile flags
    (default `default_flags()`). BuildError when it cannot be built or loaded."""
    if not isinstance(fun, ca.Function):
        raise TypeError(f"compiled() takes a casadi.Function, got {type(fun).__name__}")
    flags = tuple(default_flags() if flags is None else flags)
    key = build_key(fun, flags)
    memo = (str(Path(root) if root is not None else cache_root()), digest(key))
    with _LOCK:
        if memo in _MEMO:
            return _MEMO[memo]
    folder = cached_build(KIND, key, lambda f: _build(fun, flags, f), root)
    lib = _library(folder, fun)
    try:
        ext = ca.external(fun.name(), str(lib))
    except Exception as e:  # noqa: BLE001
        msg = (str(e).strip().splitlines() or [type(e).__name__])[-1]
        raise BuildError(f"loading {lib} failed: {msg[:300]}") from None
    same = (ext.n_in() == fun.n_in() and ext.n_out() == fun.n_out()
            and all(ext.sparsity_in(i) == fun.sparsity_in(i) for i in range(fun.n_in()))
            and all(ext.sparsity_out(i) == fun.sparsity_out(i) for i in range(fun.n_out())))
    if not same:
        raise BuildError(f"{lib} does not have the inputs and outputs of CasADi function '{fun.name()}' "
                         f"(delete {folder} and build again)")
    with _LOCK:
        return _MEMO.setdefault(memo, ext)


def compiled_all(funs, root=None, jobs: int | None = None) -> list:
    """`compiled` of each Function, the missing builds run side by side (jobs compilers at a time, default
    one per function up to 2): a call site that needs several large functions waits for the longest
    compile, not for their sum."""
    funs = list(funs)
    if jobs is None:
        jobs = min(len(funs), 2)
    if jobs <= 1 or len(funs) <= 1:
        return [compiled(f, root) for f in funs]
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(lambda f: compiled(f, root), funs))


def build_info(fun: ca.Function, root=None, flags=None) -> dict:
    """What the cache holds for fun: the folder (None when not built) and its build facts."""
    flags = tuple(default_flags() if flags is None else flags)
    folder = Path(root if root is not None else cache_root()) / KIND / digest(build_key(fun, flags))
    if not (folder / "key.json").is_file():
        return {"folder": None}
    return {"folder": str(folder), **build_facts(folder)}


class Buffered:
    """A CasADi Function called through its buffer: numpy arrays in, copies of the outputs' nonzeros out,
    no DM built (on gl3 the constraint Jacobian costs 0.46 ms this way, 4.7 ms as a DM turned into a scipy
    matrix, one-off timing). Not reentrant: one call at a time per instance."""

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.res = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self.buf, self.call = fn.buffer()
        for i, a in enumerate(self.args):
            self.buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self.buf.set_res(i, memoryview(r))

    def __call__(self, *args):
        for a, v in zip(self.args, args):
            a[:] = v
        self.call()
        return [r.copy() for r in self.res]
