"""One campaign runner, two backends: the local process pool (the default) and Ray.

A campaign is a list of :class:`Job` s: a function named by its import path and small keyword
arguments (configs, seeds, paths; never trajectories, which each job generates where it runs).
Both backends run the same function on the same arguments, so a job gives the same result on
either; only where and in which order jobs run differs.

Faults: a job whose worker process dies (or that raises) is retried once; a second failure
reports it as failed, and the campaign goes on with the others. :class:`CampaignReport` counts
the jobs that ran, were retried and failed. Ctrl-C stops the campaign (workers are terminated,
Ray tasks cancelled) and re-raises ``KeyboardInterrupt``; the callers write their result files
whole or not at all.

- ``LocalBackend(workers)``: ``workers`` processes (``spawn``), each taking one job at a time, so
  a worker that dies costs only the job it held; a fresh process replaces it.
- ``RayBackend(workers, address)``: ``ray.init(address)`` (``None``: start a local instance with
  ``workers`` CPUs; ``"auto"``: join the running cluster) and one Ray task per job, one CPU each.
  Install with ``pip install -e ".[ray]"``. On a cluster every node needs the project installed
  and the paths the jobs name (configs, suites, run directories) readable where they run.
"""

from __future__ import annotations

import importlib
import multiprocessing as mp
import os
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from raukf_gym.validation import ConfigError

BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class Job:
    """``fn`` is ``"package.module:function"``; ``kwargs`` are small and picklable."""

    key: str
    fn: str
    kwargs: dict[str, Any] = field(default_factory=dict)


@dataclass
class JobResult:
    key: str
    ok: bool
    value: Any = None
    attempts: int = 0
    error: str = ""
    wall_s: float = 0.0


@dataclass
class CampaignReport:
    backend: str
    workers: int
    results: list[JobResult]
    wall_s: float

    @property
    def n_jobs(self) -> int:
        return len(self.results)

    @property
    def retried(self) -> int:
        return sum(r.attempts > 1 for r in self.results)

    @property
    def failed(self) -> list[JobResult]:
        return [r for r in self.results if not r.ok]

    def summary(self) -> dict[str, Any]:
        return {
            "backend": self.backend,
            "workers": self.workers,
            "jobs": self.n_jobs,
            "completed": self.n_jobs - len(self.failed),
            "retried": self.retried,
            "failed": [{"job": r.key, "attempts": r.attempts, "error": r.error} for r in self.failed],
            "wall_s": round(self.wall_s, 2),
        }

    def line(self) -> str:
        f = self.failed
        return (
            f"{self.n_jobs} jobs on {self.backend} ({self.workers} workers): {self.n_jobs - len(f)} completed, {self.retried} retried, {len(f)} failed"
            + (": " + ", ".join(r.key for r in f) if f else "")
        )


def call(fn: str, kwargs: dict[str, Any]) -> Any:
    """Run job function ``fn`` (``"module:function"``) on ``kwargs``: what every backend executes."""
    module, _, name = fn.partition(":")
    return getattr(importlib.import_module(module), name)(**kwargs)


def _one_line(exc: BaseException) -> str:
    return " ".join(f"{type(exc).__name__}: {exc}".split())[:500]


# ---------------------------------------------------------------------------------------------
# local process pool
# ---------------------------------------------------------------------------------------------


def _worker_main(conn, filter_threads: int = 1) -> None:
    """A worker process: run the jobs it is sent until it gets None. Ctrl-C is the parent's to
    handle (it stops the workers), not the worker's. ``filter_threads``: the kernel threads of
    each job (the cores shared out over the workers), unless the user set them."""
    import signal

    from raukf_gym.filter.batch import THREADS_ENV

    os.environ.setdefault(THREADS_ENV, str(filter_threads))
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    while True:
        msg = conn.recv()
        if msg is None:
            return
        key, fn, kwargs = msg
        t0 = time.perf_counter()
        try:
            conn.send((key, True, call(fn, kwargs), "", time.perf_counter() - t0))
        except Exception as exc:  # reported to the parent, which decides on the retry
            conn.send((key, False, None, _one_line(exc) + " | " + traceback.format_exc(limit=2).strip().splitlines()[-1], time.perf_counter() - t0))


class _Worker:
    def __init__(self, ctx, filter_threads: int = 1):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child, filter_threads), daemon=True)
        self.proc.start()
        child.close()
        self.job: Job | None = None

    def stop(self, kill: bool = False) -> None:
        try:
            if kill:
                self.proc.kill()
            else:
                self.conn.send(None)
        except (BrokenPipeError, OSError):
            pass
        self.proc.join(timeout=5)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()


class LocalBackend:
    name = "local"

    def __init__(self, workers: int = 2):
        self.workers = max(1, int(workers))

    def run(self, jobs: Sequence[Job], on_done: Callable[[JobResult], None] | None = None, max_attempts: int = 2) -> list[JobResult]:
        from multiprocessing.connection import wait

        if self.workers == 1 and os.environ.get("RAUKF_GYM_LOCAL_INPROCESS") == "1":
            return _run_inprocess(jobs, on_done, max_attempts)
        ctx = mp.get_context("spawn")
        pending = list(jobs)
        attempts = {j.key: 0 for j in jobs}
        results: dict[str, JobResult] = {}
        from raukf_gym.filter.batch import available_cores

        n_workers = min(self.workers, len(jobs)) or 1
        threads = max(1, available_cores() // n_workers)
        workers = [_Worker(ctx, threads) for _ in range(n_workers)]

        def finish(job: Job, ok: bool, value: Any, error: str, wall_s: float) -> None:
            if ok or attempts[job.key] >= max_attempts:
                r = JobResult(job.key, ok, value, attempts[job.key], error, wall_s)
                results[job.key] = r
                if on_done is not None:
                    on_done(r)
            else:
                pending.insert(0, job)  # retried next, before the jobs that have not run yet

        try:
            while len(results) < len(jobs):
                for w in workers:
                    if w.job is None and pending:
                        w.job = pending.pop(0)
                        attempts[w.job.key] += 1
                        try:
                            w.conn.send((w.job.key, w.job.fn, w.job.kwargs))
                        except (BrokenPipeError, OSError):
                            pass  # the worker is gone: found dead below
                busy = [w for w in workers if w.job is not None]
                ready = wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout=1.0)
                for i, w in enumerate(workers):
                    if w.job is None:
                        continue
                    if w.conn in ready:
                        try:
                            key, ok, value, error, wall = w.conn.recv()
                        except (EOFError, OSError):
                            key = None
                        if key is not None:
                            job, w.job = w.job, None
                            finish(job, ok, value, error, wall)
                            continue
                    if not w.proc.is_alive():
                        job, w.job = w.job, None
                        code = w.proc.exitcode
                        w.stop(kill=True)
                        workers[i] = _Worker(ctx, threads)  # a fresh process for the next job
                        finish(job, False, None, f"worker process died (exit code {code})", 0.0)
        except BaseException:
            for w in workers:
                w.stop(kill=True)
            raise
        for w in workers:
            w.stop()
        return [results[j.key] for j in jobs]


def _run_inprocess(jobs, on_done, max_attempts):
    """Serial, in this process (tests and debugging: ``RAUKF_GYM_LOCAL_INPROCESS=1``, one worker)."""
    out = []
    for j in jobs:
        for a in range(1, max_attempts + 1):
            t0 = time.perf_counter()
            try:
                r = JobResult(j.key, True, call(j.fn, j.kwargs), a, "", time.perf_counter() - t0)
                break
            except Exception as exc:
                r = JobResult(j.key, False, None, a, _one_line(exc), time.perf_counter() - t0)
        out.append(r)
        if on_done is not None:
            on_done(r)
    return out


# ---------------------------------------------------------------------------------------------
# Ray
# ---------------------------------------------------------------------------------------------


def _ray_call(fn: str, kwargs: dict[str, Any]) -> tuple[Any, float]:
    from raukf_gym.filter.batch import THREADS_ENV

    os.environ.setdefault(THREADS_ENV, "1")  # a task holds one CPU
    t0 = time.perf_counter()
    return call(fn, kwargs), time.perf_counter() - t0


class RayBackend:
    name = "ray"

    def __init__(self, workers: int = 2, address: str | None = None):
        try:
            import ray
        except ImportError:
            raise ConfigError('--backend ray: Ray is not installed; pip install -e ".[ray]" (or use --backend local)') from None
        self.ray = ray
        self.address = address
        self.workers = max(1, int(workers))
        self._started = False

    def _init(self) -> None:
        ray = self.ray
        if ray.is_initialized():
            return
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "logging_level": "ERROR"}
        if self.address:
            kwargs["address"] = self.address
        else:
            kwargs["num_cpus"] = self.workers
        # the same hashing and single-threaded numerics on every worker as in a local pool process
        kwargs["runtime_env"] = {"env_vars": {"PYTHONHASHSEED": "0", "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}}
        try:
            ray.init(**kwargs)
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise ConfigError(f"--ray-address {self.address}: cannot connect to Ray ({_one_line(exc)})") from None
        self._started = True

    def shutdown(self) -> None:
        if self._started and self.ray.is_initialized():
            self.ray.shutdown()
            self._started = False

    def run(self, jobs: Sequence[Job], on_done: Callable[[JobResult], None] | None = None, max_attempts: int = 2) -> list[JobResult]:
        ray = self.ray
        self._init()
        remote = ray.remote(num_cpus=1, max_retries=0)(_ray_call)  # retries are ours: counted and reported
        attempts = {j.key: 1 for j in jobs}
        refs = {remote.remote(j.fn, j.kwargs): j for j in jobs}
        results: dict[str, JobResult] = {}
        try:
            while refs:
                done, _ = ray.wait(list(refs), num_returns=1, timeout=1.0)
                for ref in done:
                    job = refs.pop(ref)
                    try:
                        value, wall = ray.get(ref)
                        r = JobResult(job.key, True, value, attempts[job.key], "", wall)
                    except Exception as exc:  # a crashed worker, a lost node, or the job raised
                        if attempts[job.key] < max_attempts:
                            attempts[job.key] += 1
                            refs[remote.remote(job.fn, job.kwargs)] = job
                            continue
                        err = getattr(exc, "cause", None) or exc
                        r = JobResult(job.key, False, None, attempts[job.key], _one_line(err), 0.0)
                    results[job.key] = r
                    if on_done is not None:
                        on_done(r)
        except BaseException:
            for ref in refs:
                ray.cancel(ref, force=True)
            raise
        return [results[j.key] for j in jobs]


def make_backend(backend: str, workers: int, ray_address: str | None = None):
    if backend not in BACKENDS:
        raise ConfigError(f"--backend {backend!r}: allowed {list(BACKENDS)}")
    if backend == "ray":
        return RayBackend(workers, ray_address)
    if ray_address:
        raise ConfigError("--ray-address needs --backend ray")
    return LocalBackend(workers)


def run_campaign(jobs: Sequence[Job], backend: str = "local", workers: int = 2, ray_address: str | None = None, on_done=None) -> CampaignReport:
    """Run ``jobs`` on a backend; the report keeps the results in job order."""
    b = make_backend(backend, workers, ray_address)
    t0 = time.perf_counter()
    try:
        results = b.run(jobs, on_done)
    finally:
        if isinstance(b, RayBackend):
            b.shutdown()
    return CampaignReport(b.name, b.workers, results, time.perf_counter() - t0)


def check_backend_arguments(ns) -> None:
    """The checks of :func:`add_backend_arguments`' flags (one-line errors)."""
    if not 1 <= ns.workers <= 256:
        raise ConfigError(f"--workers {ns.workers} is out of range: allowed 1 <= workers <= 256")
    if ns.ray_address and ns.backend != "ray":
        raise ConfigError("--ray-address needs --backend ray")


def add_backend_arguments(p, workers_default: int = 2, workers_help: str = "worker processes (default: %(default)s)") -> None:
    """``--backend``, ``--ray-address`` and ``--workers`` of the campaign commands."""
    p.add_argument("--backend", default="local", choices=BACKENDS, help="local: a process pool on this machine (default); ray: Ray tasks (pip install -e \".[ray]\")")
    p.add_argument(
        "--ray-address", default=None, metavar="ADDR",
        help="with --backend ray: 'auto' joins a running cluster, host:port a given one (default: start a local instance)",
    )  # fmt: skip
    p.add_argument("--workers", type=int, default=workers_default, help=workers_help)


# ---------------------------------------------------------------------------------------------
# diagnostic jobs: fault injection (tests) and overhead measurement (benchmarks/scaling.py)
# ---------------------------------------------------------------------------------------------


def sleep_job(seconds: float = 0.0, value: Any = None) -> Any:
    """Sleep ``seconds`` and return ``value``: a job of known size."""
    time.sleep(seconds)
    return value


def dying_job(marker_dir: str, key: str, deaths: int = 1, value: Any = None) -> Any:
    """Kill its own worker process (SIGKILL) the first ``deaths`` times it runs, then return
    ``value``; ``marker_dir`` counts the attempts across processes and machines sharing it."""
    import signal

    os.makedirs(marker_dir, exist_ok=True)
    n = len([f for f in os.listdir(marker_dir) if f.startswith(key + ".")])
    with open(os.path.join(marker_dir, f"{key}.{n}"), "w"):
        pass
    if n < deaths:
        os.kill(os.getpid(), signal.SIGKILL)
    return value
