"""One executor for every sweep: independent cases run on Dask, results handed back to the driver.

    run(tasks, on_done, workers=None, scheduler=None, progress=...)

A `Task` is the unit of work (one scheme x objective x solver of the study, one divert site x scheme x
solver, one dispersion sample, ...): an importable function and its arguments, all picklable. The
workers only compute; `on_done(task, value)` runs in the driver as each case finishes (in completion
order), and that is where results are written, atomically, one file a case. So a killed worker loses
only its case in flight (Dask runs it again elsewhere), and a stopped driver loses only the cases in
flight: the next run reuses every file written.

Where it runs:
- `workers=None`: a LocalCluster sized to the machine's cores, one process a worker and one thread each
  (CasADi and Clarabel are not free-threaded; processes also keep each BLAS to one thread);
- `workers=N`: a LocalCluster of N processes;
- `workers=0`: no Dask at all, the cases one after another in this process (for debugging: breakpoints
  and tracebacks work as in plain Python);
- `scheduler="tcp://host:8786"`: an existing cluster's scheduler (its workers need this package
  installed; the configs travel with each task, so their files need not exist there).

A case that raises comes back as a `Failure` (its message and traceback), never as an exception in the
driver; a case whose worker died more often than Dask allows does too.
"""
from __future__ import annotations

import asyncio
import contextlib
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ocp import interrupt
from ocp.config import CONFIG_DIR, ConfigError, clip, config_path, load_toml, short

WORKERS_ENV = "TJUDGE_WORKERS"  # overrides [executor] workers; --workers overrides both
THREAD_ENV = {k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")}


@dataclass(frozen=True)
class Task:
    key: Any                      # unique within a sweep; what on_done and the progress lines name
    fn: Callable                  # an importable (module-level) function
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)
    label: str = ""               # for progress lines (default: str(key))
    priority: float = 0.0         # a cost hint: Dask starts higher ones first (longest first: no long tail)

    @property
    def name(self) -> str:
        return self.label or str(self.key)


@dataclass(frozen=True)
class Failure:
    """What a case that raised (or whose worker kept dying) hands back instead of its value."""
    message: str
    traceback: str = ""

    @property
    def status(self) -> str:
        return f"exception: {self.message}"


# ---------------------------------------------------------------- settings

def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def load_settings(path: str = "study.toml") -> dict:
    """`[executor]` of configs/study.toml: workers ("auto" or an integer >= 0) and scheduler ("" or an address)."""
    file = config_path(path)
    d = load_toml(file).get("executor", {})
    if not isinstance(d, dict):
        raise ConfigError(f"{file}: config key 'executor' must be a table")
    unknown = set(d) - {"workers", "scheduler"}
    if unknown:
        raise ConfigError(f"{file}: unknown config key 'executor.{sorted(unknown)[0]}'; known keys: "
                          "executor.scheduler, executor.workers")
    workers = _workers_value(d.get("workers", "auto"), f"{file}: config key 'executor.workers'")
    env = os.environ.get(WORKERS_ENV)
    if env is not None:  # a whole environment's default (a CI job, a test run), over the config's (checked first)
        try:
            env_value = "auto" if env.strip() == "auto" else int(env)
        except ValueError:
            env_value = env
        workers = _workers_value(env_value, f"environment variable {WORKERS_ENV}")
    scheduler = d.get("scheduler", "")
    if not isinstance(scheduler, str):
        raise ConfigError(f"{file}: config key 'executor.scheduler' must be a string (an address such as "
                          f"\"tcp://host:8786\", or \"\" for a local cluster), got {scheduler!r}")
    return {"workers": workers, "scheduler": scheduler or None}


def _workers_value(value, where: str):
    """None for "auto", else the worker count; refused outside [0, 1024]."""
    if value == "auto":
        return None
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 1024:
        raise ConfigError(f"{where} must be \"auto\" or an integer in [0, 1024], got {value!r}")
    return value


def _workers_arg(text: str) -> int:
    import argparse

    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--workers must be an integer in [0, 1024], got {text!r}") from None
    if not 0 <= n <= 1024:
        raise argparse.ArgumentTypeError(f"--workers must be an integer in [0, 1024], got {n}")
    return n


def add_arguments(parser) -> None:
    """--workers, --scheduler and --quiet, the same on every sweep command."""
    parser.add_argument("--workers", type=_workers_arg, default=None, metavar="N",
                        help="Dask worker processes of a local cluster (default: configs/study.toml "
                             "[executor] workers, 'auto' = the machine's cores); 0 runs the cases one after "
                             "another in this process")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run on an existing Dask cluster, e.g. tcp://host:8786 (default: "
                             "[executor] scheduler; none = a local cluster)")
    parser.add_argument("--quiet", action="store_true", help="no per-case lines and no progress bar")


def from_args(args) -> dict:
    """workers / scheduler / quiet of a parsed command line, the config filling what it leaves out."""
    cfg = load_settings()
    workers = getattr(args, "workers", None)
    scheduler = getattr(args, "scheduler", None)
    return {"workers": cfg["workers"] if workers is None else workers,
            "scheduler": scheduler if scheduler is not None else cfg["scheduler"],
            "quiet": bool(getattr(args, "quiet", False))}


def describe(workers, scheduler) -> str:
    if scheduler:
        return f"Dask cluster at {scheduler}"
    if workers == 0:
        return "serial, in this process"
    n = available_cores() if workers is None else workers
    return f"Dask LocalCluster, {n} worker process{'es' if n != 1 else ''} x 1 thread"


# ---------------------------------------------------------------- progress

class Progress:
    """`[done/total]` lines with elapsed time and an estimate of the rest; a one-line bar on a terminal.

    Per-case lines go to `log` (stdout) unless quiet; the bar goes to stderr only when it is a terminal."""

    def __init__(self, total: int, label: str = "", quiet: bool = False, log=print, stream=None):
        self.total, self.label, self.quiet, self.log = total, label, quiet, log
        self.stream = stream if stream is not None else sys.stderr
        self.bar = not quiet and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.done, self.t0 = 0, time.perf_counter()

    def eta(self) -> float | None:
        if self.done == 0 or self.done >= self.total:
            return None
        return (time.perf_counter() - self.t0) / self.done * (self.total - self.done)

    def status(self) -> str:
        el = time.perf_counter() - self.t0
        eta = self.eta()
        return (f"[{self.done}/{self.total}] {_clock(el)} elapsed"
                + (f", ~{_clock(eta)} left" if eta is not None else ""))

    def step(self, message: str = "") -> None:
        self.done += 1
        self._clear()
        if not self.quiet and message:
            self.log(f"{self.status()} {message}")
        self._draw()

    def note(self, message: str) -> None:
        """A line that is not a finished case (a reuse decision, a warning)."""
        self._clear()
        if not self.quiet:
            self.log(message)
        self._draw()

    def _draw(self) -> None:
        if self.bar and self.done < self.total:
            self.stream.write(f"\r{self.label} {self.status()}")
            self.stream.flush()

    def _clear(self) -> None:
        if self.bar:
            self.stream.write("\r\033[K")
            self.stream.flush()

    def close(self) -> None:
        self._clear()


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


# ---------------------------------------------------------------- the worker side

def config_bundle() -> dict:
    """The text of every config file this run reads (the --configs folder's where it has one), so that a
    worker on another machine, or started with another working folder, reads the same settings."""
    return {p.name: config_path(p.name).read_text() for p in sorted(CONFIG_DIR.glob("*.toml"))}


_materialized: dict = {}


def _use_bundle(bundle: dict) -> None:
    import hashlib
    import tempfile

    from ocp.config import set_config_dir

    digest = hashlib.sha256(repr(sorted(bundle.items())).encode()).hexdigest()[:16]
    folder = _materialized.get(digest)
    if folder is None:
        folder = Path(tempfile.mkdtemp(prefix=f"configs-{digest}-"))
        for name, text in bundle.items():
            (folder / name).write_text(text)
        _materialized[digest] = folder
    set_config_dir(folder)


def _call(bundle: dict, fn: Callable, args: tuple, kwargs: dict):
    """What a Dask worker runs: the driver's configs, one BLAS thread, then the case."""
    from threadpoolctl import threadpool_limits

    _use_bundle(bundle)
    with threadpool_limits(1):
        return fn(*args, **kwargs)


# ---------------------------------------------------------------- the driver side

def run(tasks: list, on_done: Callable, workers: int | None = None, scheduler: str | None = None,
        progress: Progress | None = None) -> dict:
    """Run every task, calling `on_done(task, value_or_Failure)` in the driver as each finishes; return
    {"cases": n, "wall_s": ..., "where": describe(...)}.

    Ctrl-C (KeyboardInterrupt) cancels the cases in flight, shuts the local cluster down and propagates."""
    tasks = list(tasks)
    keys = [t.key for t in tasks]
    if len(set(keys)) != len(keys):
        raise ValueError("executor: two tasks of one sweep share a key")
    t0 = time.perf_counter()
    if tasks:
        if workers == 0 and not scheduler:
            _run_serial(tasks, on_done)
        else:
            _run_dask(tasks, on_done, workers, scheduler)
    return {"cases": len(tasks), "wall_s": time.perf_counter() - t0, "where": describe(workers, scheduler)}


def _run_serial(tasks, on_done) -> None:
    for task in tasks:
        try:
            value = task.fn(*task.args, **task.kwargs)
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # recorded, never lost; the sweep goes on
            value = Failure(_message(exc), traceback.format_exc())
        interrupt.check()  # a Ctrl-C a solver swallowed: this case is not handed on
        on_done(task, value)


def _message(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _cluster(workers: int | None):
    import logging

    from distributed import LocalCluster

    n = available_cores() if workers is None else workers
    # Dask's own log lines below CRITICAL stay quiet, in the workers too: a case's exception reaches the driver
    # as a Failure with its traceback, a worker that died as a retry or a Failure; what is left is shutdown
    # noise (a busy worker's heartbeat to a scheduler that a Ctrl-C closed, with a traceback)
    return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                        silence_logs=logging.CRITICAL, env=dict(THREAD_ENV), preload=["compare.store.executor"],
                        # the scheduler's HTTP endpoints (health, metrics) on a free port: no clash, no warning
                        scheduler_kwargs={"dashboard_address": ":0"})


def dask_setup(worker) -> None:
    """Run by each local worker process as it starts (Dask preload): Ctrl-C at the terminal reaches the
    whole process group, and it is the driver's to handle (cancel, shut the cluster down, one line);
    a worker that took it too would die with a traceback of its own. (The worker started from the fork
    server already ignores it; this covers a worker that did not.)"""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


# Local workers are forked from a server that ignores SIGINT from its first instruction: a worker spawned
# afresh takes seconds to import Dask before its preload can ignore Ctrl-C, and one pressed then ended in
# the worker's own KeyboardInterrupt traceback. An ignored signal survives fork and exec; a handler does not.
START_METHOD = "forkserver"


def _start_fork_server() -> None:
    """Start the fork server (once a process) with SIGINT ignored and one BLAS thread: both pass to every
    worker forked from it, restarts included. The driver's own handler is back within milliseconds."""
    import signal
    import threading

    from distributed.utils import get_mp_context
    from multiprocessing import forkserver

    get_mp_context()  # Dask's preload list for the server (distributed, numpy, ...): workers fork ready
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update(THREAD_ENV)
    try:
        forkserver.ensure_running()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        if main:
            signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _sigint_deferred():
    """A Ctrl-C while the local cluster starts is acted on once it stands (and can be shut down): one
    raised inside LocalCluster() left a half-started cluster whose exit hook failed with a traceback."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: got.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if got and callable(previous):
        previous(signal.SIGINT, None)  # the run's own handler: flags the interrupt and raises it
    elif got:
        raise KeyboardInterrupt


def _run_dask(tasks, on_done, workers, scheduler) -> None:
    import dask
    from distributed import as_completed

    local = {} if scheduler else {"distributed.worker.multiprocessing-method": START_METHOD}
    cluster = None
    with dask.config.set(local):  # for the cluster's whole life: a worker Dask restarts forks the same way
        try:
            if not scheduler:
                _start_fork_server()
                with _sigint_deferred():
                    cluster = _cluster(workers)
            with _client(scheduler or cluster) as client:
                bundle = client.scatter(config_bundle(), broadcast=True) if scheduler else config_bundle()
                by_future = {}
                # submitted longest first: the scheduler hands the first ones to idle workers as they arrive
                for task in sorted(tasks, key=lambda t: -t.priority):
                    fut = client.submit(_call, bundle, task.fn, task.args, task.kwargs, pure=False,
                                        priority=task.priority, key=f"case-{len(by_future)}-{_slug(task.name)}")
                    by_future[fut] = task
                try:
                    for fut in as_completed(list(by_future), loop=client.loop):
                        task = by_future[fut]
                        try:
                            value = fut.result()
                        except KeyboardInterrupt:
                            raise
                        except Exception as exc:  # the case raised, or its worker died too often
                            value = Failure(_message(exc), "".join(traceback.format_exception(exc)))
                        interrupt.check()
                        on_done(task, value)
                        fut.release()
                except BaseException:
                    client.cancel(list(by_future), force=True)
                    raise
        finally:
            if cluster is not None:
                cluster.close(timeout=10)


CONNECT_TIMEOUT_S = 10


def _client(target):
    """A client of the local cluster, or of the scheduler at an address (checked first: a one-line error
    when nothing answers there within CONNECT_TIMEOUT_S, instead of Dask's retries and tracebacks)."""
    from distributed import Client

    if not isinstance(target, str):
        return Client(target, set_as_default=False)
    check_scheduler(target)
    return Client(target, set_as_default=False, timeout=CONNECT_TIMEOUT_S)


# The transports a command, in its own process, can reach a scheduler by. Dask also registers inproc://
# (a scheduler inside this very process: a command's never is, so it stalled 20 s and ended in a
# traceback) and ucx:// (a stub in this Dask: the transport moved to the distributed-ucxx package).
NETWORK = ("tcp", "tls", "ws", "wss")
WHY_NOT = {"inproc": "in-process transport: it reaches only a scheduler inside this very process, and a "
                     "command's scheduler runs in another",
           "ucx": "a stub in this Dask: the ucx transport moved to the distributed-ucxx package"}


def check_scheduler(address: str) -> None:
    """Refuse an address that is malformed, of a transport a command cannot use, without the TLS
    certificates its transport needs, or where no Dask scheduler answers."""
    import socket

    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import backends

    quoted, shown = short(address), clip(address, 160)
    allowed = ", ".join(f"{p}://host:port" for p in NETWORK)
    try:
        proto, loc = parse_address(address)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"--scheduler {quoted}: not a scheduler address such as tcp://host:8786 "
                          f"({clip(_message(exc), 200)})") from None
    if proto not in NETWORK:
        why = WHY_NOT.get(proto) or (f"Dask's '{clip(proto, 40)}' transport is not one a command can use" if proto in backends
                                      else f"no Dask protocol '{clip(proto, 40)}'")
        raise ConfigError(f"--scheduler {quoted}: not a scheduler address such as tcp://host:8786 ({why}); "
                          f"allowed: {allowed}")
    try:
        host, port = parse_host_port(loc)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"--scheduler {quoted}: not a scheduler address such as tcp://host:8786 "
                          f"({clip(_message(exc), 200)})") from None
    connection_args = {}
    if proto in ("tls", "wss"):  # the client's certificates come from Dask's config, as Client() reads them
        from distributed.security import Security

        connection_args = Security().get_connection_args("client")
        if connection_args.get("ssl_context") is None:
            raise ConfigError(f"--scheduler {shown}: a {proto}:// scheduler needs the client's TLS certificates "
                              "in Dask's config (distributed.comm.tls.ca-file, .client.cert, .client.key), and "
                              "none are set")
    try:
        socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S).close()
    except UnicodeError:  # a host name the IDNA codec refuses (a label over 63 characters, ...)
        raise ConfigError(f"--scheduler {shown}: not a valid host name") from None
    except OSError as exc:
        raise ConfigError(f"--scheduler {shown}: no Dask scheduler answers there "
                          f"({exc.strerror or _message(exc)})") from None
    try:  # something listens: is it a Dask scheduler?
        info = asyncio.run(asyncio.wait_for(_identity(address, connection_args), CONNECT_TIMEOUT_S))
    except Exception:  # anything else that listens there fails in its own way (garbage frame sizes, ...)
        raise ConfigError(f"--scheduler {shown}: something answers there but does not speak the Dask "
                          f"protocol (not a Dask scheduler)") from None
    if not isinstance(info, dict) or info.get("type") != "Scheduler":
        raise ConfigError(f"--scheduler {shown}: what answers there is not a Dask scheduler")


async def _identity(address: str, connection_args: dict):
    from distributed.core import rpc

    async with rpc(address, connection_args=connection_args) as r:
        return await r.identity()


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text)[:60]
