"""Generated C, built once: one cache of compiled artefacts keyed by what shapes them.

Every family that hands generated code to the system compiler (the SCP subproblem's QOCOGEN solver,
CasADi's generated functions) goes through here, so the rules are the same for all of them:

* a build lives in `<root>/<kind>/<digest>/`, the digest a hash of a JSON key that holds everything that
  shapes the code (a sparsity pattern, the generator's options and version); the key is stored beside it
  as `key.json`, so a folder says what it is;
* a missing build is made in a temporary folder next to its place and renamed into place when it is
  complete (a killed build leaves no half folder that looks finished); a lock file serializes two
  processes (Dask workers) that want the same build, and the second one reuses the first one's;
* no compiler, or a build that fails, is a `BuildError` whose message is one line naming what is missing
  or the first compiler error, never a silent fall-back to something else.

The root is `TJUDGE_BUILD_DIR` when set, else `$XDG_CACHE_HOME/transcription-judge` (default
`~/.cache/transcription-judge`): outside the checkout, so a fresh clone reuses what this machine built.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

BUILD_DIR_ENV = "TJUDGE_BUILD_DIR"


class BuildError(RuntimeError):
    """Generated code could not be built (no compiler, a compile error, a generator failure)."""


def cache_root() -> Path:
    if os.environ.get(BUILD_DIR_ENV):
        return Path(os.environ[BUILD_DIR_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "transcription-judge"


def digest(key: dict) -> str:
    """A short stable hash of a JSON-able key (sorted keys, so dict order does not matter)."""
    text = json.dumps(key, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def compiler() -> str:
    """The C compiler: $CC when set, else cc or gcc on PATH. BuildError when there is none."""
    cc = os.environ.get("CC")
    if cc:
        if shutil.which(cc.split()[0]) is None:
            raise BuildError(f"no C compiler: CC={cc!r} is not on PATH")
        return cc
    for name in ("cc", "gcc", "clang"):
        if shutil.which(name):
            return name
    raise BuildError("no C compiler: none of cc, gcc, clang is on PATH (install gcc, or set CC)")


def compile_shared(sources, out: Path, include_dirs=(), flags=("-O2",), libs=("-lm",), cwd=None) -> float:
    """Compile C sources into the shared library `out`; the compile's wall seconds. BuildError naming
    the first error line when the compiler fails."""
    cc = compiler()
    cmd = [*cc.split(), "-shared", "-fPIC", *flags, *(f"-I{d}" for d in include_dirs), *map(str, sources),
           "-o", str(out), *libs]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    if proc.returncode != 0:
        lines = [ln for ln in (proc.stderr or proc.stdout).splitlines() if "error" in ln.lower()]
        first = (lines or (proc.stderr or proc.stdout).splitlines() or ["(no output)"])[0].strip()
        raise BuildError(f"compiling {out.name} failed ({cc}, exit {proc.returncode}): {first[:300]}")
    return time.perf_counter() - t0


def cached_build(kind: str, key: dict, build: Callable[[Path], dict | None], root: Path | None = None) -> Path:
    """The folder of the build `key` of `kind`, made by `build(folder)` when it is not there yet.

    `build` writes everything into the folder it is given and may return a dict of facts (times, sizes)
    that is stored as `build.json`. The folder is complete when this returns; `key.json` holds the key.
    """
    root = Path(root) if root is not None else cache_root()
    place = root / kind / digest(key)
    if (place / "key.json").is_file():
        return place
    place.parent.mkdir(parents=True, exist_ok=True)
    with open(place.parent / f"{place.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # a second builder waits here, then finds the first one's build
        try:
            if (place / "key.json").is_file():
                return place
            tmp = Path(tempfile.mkdtemp(prefix=f"{place.name}.tmp-", dir=place.parent))
            try:
                t0 = time.perf_counter()
                facts = build(tmp) or {}
                facts = {"build_s": time.perf_counter() - t0, "python": sys.version.split()[0], **facts}
                (tmp / "build.json").write_text(json.dumps(facts, indent=1, default=str))
                (tmp / "key.json").write_text(json.dumps(key, indent=1, sort_keys=True, default=str))
                if place.exists():  # an incomplete leftover (no key.json): replace it
                    shutil.rmtree(place)
                os.rename(tmp, place)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return place


def build_facts(place: Path) -> dict:
    """What `cached_build` recorded of a build (build_s and the builder's own facts)."""
    try:
        return json.loads((Path(place) / "build.json").read_text())
    except (OSError, ValueError):
        return {}
