"""The sweep executor: serial and Dask give the same cases; a worker killed mid-sweep loses nothing and
duplicates nothing; a driver stopped mid-sweep resumes from the files it wrote."""
import contextlib
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest

from compare.store import executor
from compare.judge import validate
from compare.cli import main
from compare.sweeps.study import case_path, run_study
from ocp.config import CONFIG_DIR, ConfigError


ROOT = Path(__file__).resolve().parent.parent
# three of the cheapest min-fuel cases (about a second each): what is tested is where they run, not how
METHODS = ["trapezoidal", "gl1", "gl2"]


@pytest.fixture(scope="module")
def refs(min_fuel_refs):
    """The min-fuel reference of the small options (solved once a test run, conftest.py)."""
    return min_fuel_refs


def _fresh(tmp_path, refs):
    out = tmp_path / "out"
    shutil.copytree(refs[0] / "reference", out / "reference")
    return out


def _case_lines(lines):
    return [l for l in lines if re.match(r"\[\d+/\d+\] ", l)]


def test_progress_lines_count_cases_and_estimate():
    lines = []
    bar = executor.Progress(3, "t", log=lines.append)
    bar.step("a")
    bar.note("a note")
    bar.step("b")
    assert lines[0].startswith("[1/3] 0:00 elapsed, ~0:00 left a") and lines[1] == "a note"
    assert lines[2].startswith("[2/3] ")
    quiet = []
    executor.Progress(2, "t", quiet=True, log=quiet.append).step("x")
    assert quiet == []


def test_a_failing_case_comes_back_as_failure_serial_and_dask():
    tasks = [executor.Task(i, int, (v,)) for i, v in enumerate(["1", "x", "3"])]
    for workers in (0, 1):
        got = {}
        executor.run(tasks, lambda t, v: got.__setitem__(t.key, v), workers=workers)
        assert got[0] == 1 and got[2] == 3
        assert isinstance(got[1], executor.Failure) and "invalid literal" in got[1].message


def test_duplicate_keys_and_bad_settings_are_refused(tmp_path, monkeypatch):
    monkeypatch.delenv(executor.WORKERS_ENV, raising=False)
    with pytest.raises(ValueError, match="share a key"):
        executor.run([executor.Task(1, int), executor.Task(1, int)], lambda *a: None, workers=0)
    (tmp_path / "study.toml").write_text((CONFIG_DIR / "study.toml").read_text()
                                         .replace('workers = "auto"', "workers = -2"))
    with pytest.raises(ConfigError, match=r"executor.workers.*\[0, 1024\]"):
        executor.load_settings(str(tmp_path / "study.toml"))
    monkeypatch.setenv(executor.WORKERS_ENV, "two")
    with pytest.raises(ConfigError, match="TJUDGE_WORKERS"):
        executor.load_settings()
    monkeypatch.setenv(executor.WORKERS_ENV, "3")
    assert executor.load_settings()["workers"] == 3
    with pytest.raises(ConfigError, match="no Dask scheduler answers there"):
        executor.check_scheduler("tcp://127.0.0.1:9")
    with pytest.raises(ConfigError, match="not a scheduler address"):
        executor.check_scheduler("no port here")


def _is_worker(p) -> bool:
    """A local worker process: forked by the fork server (whose command line it shares), or spawned."""
    line = " ".join(p.cmdline())
    return "spawn_main" in line or ("forkserver" in line and "forkserver" in " ".join(p.parent().cmdline()))


def test_dask_sweep_with_a_killed_worker_has_every_case_once(tmp_path, problem, small_options, refs):
    """2-worker LocalCluster; as soon as the first case is written, the worker processes are killed (the
    nanny starts new ones, Dask reruns their cases): every case ends written, each reported once, and the
    answers equal the serial run's."""
    out = _fresh(tmp_path, refs)
    vcfg = validate.load_validation()
    me = psutil.Process()
    killed = []

    def killer():
        cases = case_path(out, "ipopt", METHODS[0], "min-fuel").parent
        deadline = time.time() + 120
        while time.time() < deadline and not (cases.is_dir() and any(cases.glob("*.json"))):
            time.sleep(0.05)
        for p in me.children(recursive=True):  # the worker processes the nannies had forked
            try:
                if _is_worker(p) and p.is_running():
                    p.send_signal(signal.SIGKILL)
                    killed.append(p.pid)
                    break  # one worker
            except psutil.NoSuchProcess:
                pass

    lines = []
    t = threading.Thread(target=killer, daemon=True)
    t.start()
    recs = run_study(problem, "ipopt", METHODS, ["min-fuel"], out, refs[1], vcfg, options=small_options,
                     progress=lines.append, workers=2)
    t.join(5)
    assert killed, "no worker process was found to kill"
    case_lines = _case_lines(lines)
    assert len(case_lines) == len(METHODS)
    for m in METHODS:
        assert sum(f" {m} min-fuel:" in l for l in case_lines) == 1
    files = sorted(p.name for p in (out / "ipopt" / "cases").glob("*.json"))
    assert files == sorted(f"{m}_min-fuel.json" for m in METHODS)
    assert [r["method"] for r in recs] == METHODS and all(r["success"] for r in recs)
    # the same answers as a serial run of the same cases
    out0 = _fresh(tmp_path / "serial", refs)
    serial = run_study(problem, "ipopt", METHODS, ["min-fuel"], out0, refs[1], vcfg, options=small_options,
                       progress=lambda *_: None, workers=0)
    for a, b in zip(recs, serial):
        assert a["iterations"] == b["iterations"] and a["optim"] == b["optim"] and a["ol"] == b["ol"]
        assert abs(a["m_final"] - b["m_final"]) <= 1e-9


def _reduced_configs(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for f in CONFIG_DIR.glob("*.toml"):
        shutil.copy(f, folder / f.name)
    study = (folder / "study.toml").read_text()
    study = study.replace("s = [4.0, 5.0, 7.0, 10.0, 14.0]", "s = [5.0]")
    study = study.replace("lateral_thrust = [0.1, 0.3, 1.0]", "lateral_thrust = [0.1]")
    assert "s = [5.0]" in study and "lateral_thrust = [0.1]" in study
    (folder / "study.toml").write_text(study)
    return folder


def test_driver_stopped_mid_sweep_resumes(tmp_path, refs):
    """The study as a real process on a 1-worker cluster: Ctrl-C once the first case is written. It stops
    (exit 130, one line saying how to resume), keeps what finished, and the rerun (on a 1-worker cluster
    too) reuses those cases and solves only the rest."""
    configs = _reduced_configs(tmp_path / "configs")
    out = _fresh(tmp_path, refs)  # the stored reference is current for these configs: only cases are solved
    cmd = [sys.executable, "-m", "compare", "--configs", str(configs), "--methods", ",".join(METHODS),
           "--objectives", "min-fuel", "--out", str(out), "--workers", "1"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    cases = out / "ipopt" / "cases"
    deadline = time.time() + 240
    while time.time() < deadline and not (cases.is_dir() and any(cases.glob("*.json"))):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C reaches the whole process group
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr[-2000:]
    assert "run the same command again to resume" in stderr
    assert "Traceback" not in stderr, stderr[-2000:]
    assert "solving with" not in stdout  # the copied reference was reused
    done = sorted(p.stem for p in cases.glob("*.json"))
    assert 1 <= len(done) < len(METHODS)
    for p in cases.glob("*.json"):
        json.loads(p.read_text())  # every file kept is whole
    # the same command again, by the command line's main in this process (a second process start would
    # only repeat what the first one showed)
    text, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(text), contextlib.redirect_stderr(err):
        rc = main(cmd[3:])
    assert rc == 0, err.getvalue()[-2000:]
    reused = [l for l in text.getvalue().splitlines() if ": reused " in l]
    assert len(reused) == len(done)
    assert sorted(p.stem for p in cases.glob("*.json")) == sorted(f"{m}_min-fuel" for m in METHODS)
    assert f"{len(METHODS) - len(done)} cases solved (Dask LocalCluster" in text.getvalue()
