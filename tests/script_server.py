"""Runs the README's benchmark scripts as ``python SCRIPT ARGS...`` would, in forks of one
interpreter that has already imported the package and loaded its compiled kernels: a script then
starts without the interpreter, the imports and the numba cache of the filter kernel (about 3 s
each; a process pool it forks inherits the loaded kernel too). The two README script
files, run one after the other with warm caches: 337 s and 327 s before, 281 s and 242 s after.

The server is its own process (started with this file as its script, single-threaded, so a fork
of it is safe), not the pytest worker (whose execnet threads a fork would copy mid-flight). Each
script runs in a fresh fork with the command line's own ``sys.argv``, ``sys.path[0]`` (the
script's folder), working directory, environment and ``__name__ == "__main__"``; its stdin is
/dev/null and its stdout and stderr go to files. What the fork shares with its siblings is only
what the server imported before forking; a script imports the rest itself, as it would alone.

Protocol (one JSON line each way): the client sends ``{"argv", "cwd", "stdout", "stderr"}``, the
server answers ``{"pid"}`` at the fork and ``{"rc"}`` when the script ends (an exit status, or
minus the signal that killed it).
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time


def _preload() -> None:
    """What every script would load on its own: the package, its plotting backend and the filter
    kernel's compiled code (as ``conftest.compiled_kernels``)."""
    import matplotlib

    matplotlib.use("Agg")
    import numpy  # noqa: F401
    import scipy.stats  # noqa: F401
    import yaml  # noqa: F401
    from tiny import load_kernels  # this file's folder, tests/, is sys.path[0]

    import raukf_gym.evaluation  # noqa: F401

    load_kernels()


def _run_script(argv: list[str]) -> int:
    """In the fork: run ``argv`` (a script and its arguments, or ``-c`` and code) as ``python argv...``
    would; its exit status."""
    import runpy
    import traceback

    try:
        if argv[0] == "-c":
            import types

            sys.argv, sys.path[0] = ["-c", *argv[2:]], ""
            sys.modules["__main__"] = main = types.ModuleType("__main__")
            exec(compile(argv[1], "<string>", "exec"), main.__dict__)
        else:
            sys.argv, sys.path[0] = list(argv), os.path.dirname(os.path.abspath(argv[0]))
            runpy.run_path(argv[0], run_name="__main__")
    except SystemExit as e:
        code = e.code
        if code is None:
            return 0
        if isinstance(code, int):
            return code
        print(code, file=sys.stderr)
        return 1
    except BaseException:
        traceback.print_exc()
        return 1
    return 0


def _start_script(job: dict, replies) -> int:
    """In the fork: the script's stdin, stdout, stderr and working directory, then the script; its exit status."""
    try:
        replies.close()  # a script, or a pool worker it leaves behind, must not hold the replies' pipe open
        os.chdir(job["cwd"])
        os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
        os.dup2(os.open(job["stdout"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644), 1)
        os.dup2(os.open(job["stderr"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644), 2)
        sys.stdin, sys.stdout, sys.stderr = open(0, closefd=False), open(1, "w", closefd=False), open(2, "w", closefd=False)
    except BaseException:
        import traceback

        traceback.print_exc()
        return 1
    return _run_script(job["argv"])


def serve() -> None:
    reply_fd = os.dup(1)  # the replies' pipe; the server's own prints (and warnings) go to stderr
    os.dup2(2, 1)
    replies, commands = os.fdopen(reply_fd, "w"), sys.stdin
    _preload()
    replies.write(json.dumps({"ready": True}) + "\n")
    replies.flush()
    for line in commands:
        job = json.loads(line)
        pid = os.fork()
        if pid == 0:  # the script's process: it never returns to this loop, and ends as python ends (threads joined, atexit run, streams flushed)
            sys.exit(_start_script(job, replies))
        replies.write(json.dumps({"pid": pid}) + "\n")
        replies.flush()
        _, status = os.waitpid(pid, 0)
        replies.write(json.dumps({"rc": os.waitstatus_to_exitcode(status)}) + "\n")
        replies.flush()


class ScriptServer:
    """A client of the server above: ``run(argv, cwd, timeout_s)`` gives what
    ``subprocess.run([sys.executable, *argv], cwd=cwd, capture_output=True, text=True, timeout=timeout_s)``
    would (a ``CompletedProcess``), raising ``subprocess.TimeoutExpired`` on a timeout after killing
    the script. Started on the first run, so that it loads kernels another process has compiled."""

    def __init__(self, scratch_dir: str) -> None:
        self.scratch_dir = scratch_dir
        self.proc: subprocess.Popen | None = None
        self.pending = b""  # reply bytes read from the pipe, not yet a whole line
        self.n_runs = 0

    def _reply(self, timeout_s: float) -> dict:
        """The server's next reply line, read from the pipe's bytes: a buffered reader could hold
        the ``rc`` line read with the ``pid`` one, where ``select`` no longer sees it."""
        deadline = time.monotonic() + timeout_s
        while b"\n" not in self.pending:
            ready, _, _ = select.select([self.proc.stdout], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:
                raise TimeoutError
            chunk = os.read(self.proc.stdout.fileno(), 65536)
            if not chunk:
                raise RuntimeError(f"the script server ended (status {self.proc.wait()})")
            self.pending += chunk
        line, self.pending = self.pending.split(b"\n", 1)
        return json.loads(line)

    def _start(self) -> None:
        self.proc = subprocess.Popen([sys.executable, os.path.abspath(__file__)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0)
        assert self._reply(600.0) == {"ready": True}

    def run(self, argv: list[str], cwd: str, timeout_s: float) -> subprocess.CompletedProcess:
        if self.proc is None:
            self._start()
        self.n_runs += 1
        out = os.path.join(self.scratch_dir, f"script_{self.n_runs}.stdout")
        err = os.path.join(self.scratch_dir, f"script_{self.n_runs}.stderr")
        command = (json.dumps({"argv": argv, "cwd": str(cwd), "stdout": out, "stderr": err}) + "\n").encode()
        while command:  # an unbuffered pipe may take part of a long line (a README snippet) at a time
            command = command[self.proc.stdin.write(command) :]
        pid = self._reply(60.0)["pid"]
        try:
            rc = self._reply(timeout_s)["rc"]
        except TimeoutError:
            os.kill(pid, signal.SIGKILL)
            self._reply(60.0)
            raise subprocess.TimeoutExpired(argv, timeout_s) from None
        with open(out) as fo, open(err) as fe:
            return subprocess.CompletedProcess([sys.executable, *argv], rc, fo.read(), fe.read())

    def close(self) -> None:
        if self.proc is not None:
            self.proc.stdin.close()
            self.proc.wait(60)
            self.proc = None


if __name__ == "__main__":
    serve()
