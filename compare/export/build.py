"""Build an exported project with CMake and make, one compile at a time; each failure is one line.

The compiler is the one every generated build of the project uses (`ocp.build_cache.compiler`: $CC, else
cc, gcc or clang on PATH), handed to CMake, so a missing compiler is said before CMake runs. A build is
cached like every generated build (`ocp.build_cache.cached_build`, kind "export"), keyed by the digest of
the project's files and the compiler: exporting the same thing again (a test run, a timing run) reuses the
program instead of compiling the generated solver again (a minute and a half at 15 nodes).
"""
from __future__ import annotations

import hashlib
import shutil
import subprocess
import time
from pathlib import Path

from ocp.build_cache import BuildError, build_facts, cached_build, compiler

from .csource import PROGRAM
from .plan import ExportError


def _first_error(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if "error" in ln.lower()]
    return (lines or [ln.strip() for ln in text.splitlines() if ln.strip()] or ["(no output)"])[0][:300]


def _run(cmd, what: str, cwd=None) -> None:
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    except OSError as exc:
        raise ExportError(f"{what}: cannot run {cmd[0]} ({exc.strerror or exc})") from None
    if proc.returncode != 0:
        raise ExportError(f"{what} failed (exit {proc.returncode}): {_first_error(proc.stderr + proc.stdout)}")


KIND = "export"
FORMAT = 1  # bump when the way a project is built here changes


def tools() -> str:
    """The compiler's path; ExportError (one line) when it, cmake or make is missing."""
    try:
        cc = compiler()
    except BuildError as exc:
        raise ExportError(str(exc)) from None
    for tool in ("cmake", "make"):
        if shutil.which(tool) is None:
            raise ExportError(f"no {tool} on PATH: the exported project builds with CMake and make (install them)")
    return shutil.which(cc.split()[0]) or cc


def project_digest(project: Path) -> str:
    """A hash of every file the build reads (paths and contents): not the build folder, the program or
    export.json (a description of the project, with facts of the run that wrote it)."""
    h = hashlib.sha256()
    for f in sorted(p for p in Path(project).rglob("*") if p.is_file() and "build" not in p.relative_to(project).parts
                    and p.name not in (PROGRAM, "export.json")):
        h.update(str(f.relative_to(project)).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def build(project: Path, root=None) -> dict:
    """The program of `project`, built (or found) in the build cache and copied to project/PROGRAM; its
    path, whether the cache had it, and the configure and build seconds of the build that made it."""
    project = Path(project)
    cc_path = tools()
    key = {"project": project_digest(project), "compiler": cc_path, "format": FORMAT}
    made = []

    def make(folder: Path) -> dict:
        made.append(True)
        shutil.copytree(project, folder / "project", ignore=shutil.ignore_patterns("build", PROGRAM))
        return compile_project(folder / "project", cc_path)

    try:
        folder = cached_build(KIND, key, make, root=root)
    except BuildError as exc:
        raise ExportError(str(exc)) from None
    program = project / PROGRAM
    shutil.copy2(folder / "project" / "build" / PROGRAM, program)
    facts = build_facts(folder)
    return {"program": str(program), "reused": not made, "folder": str(folder),
            "configure_s": facts.get("configure_s"), "build_s": facts.get("make_s")}


def compile_project(project: Path, cc_path: str) -> dict:
    """cmake and make -j1 in project/build."""
    out = project / "build"
    t0 = time.perf_counter()
    _run(["cmake", "-S", str(project), "-B", str(out), f"-DCMAKE_C_COMPILER={cc_path}",
          "-G", "Unix Makefiles"], "cmake (configure)")
    configure_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    _run(["make", "-j1", "-C", str(out)], "make (build)")
    program = out / PROGRAM
    if not program.is_file():
        raise ExportError(f"make finished but {program} is not there")
    return {"configure_s": configure_s, "make_s": time.perf_counter() - t1}
