"""The README tests' script runner (``script_server.py``) gives what ``python SCRIPT ...`` gives:
exit status, stdout, stderr, ``sys.argv``, ``sys.path[0]``, working directory, ``__main__``,
atexit handlers, a traceback on an exception, a timeout that kills only the script."""

from __future__ import annotations

import subprocess
import sys

import pytest

SCRIPT = """
import atexit, os, sys
import sibling
atexit.register(print, "at exit")
print("argv", sys.argv[1:], "cwd", os.path.basename(os.getcwd()), "name", __name__, "sibling", sibling.VALUE)
print("to stderr", file=sys.stderr)
if sys.argv[1:] == ["raise"]:
    raise ValueError("bad value")
if sys.argv[1:] == ["message"]:
    sys.exit("error: a message")
if sys.argv[1:] == ["sleep"]:
    import time
    time.sleep(60)
sys.exit(int(sys.argv[1]) if sys.argv[1:] and sys.argv[1].isdigit() else 0)
"""


@pytest.fixture
def script(tmp_path):
    (tmp_path / "tool").mkdir()
    (tmp_path / "tool" / "sibling.py").write_text("VALUE = 7\n")
    (tmp_path / "tool" / "script.py").write_text(SCRIPT)
    (tmp_path / "here").mkdir()
    return str(tmp_path / "tool" / "script.py"), tmp_path / "here"


@pytest.mark.parametrize("args", [[], ["3"], ["raise"], ["message"], ["a", "b c"]])
def test_a_script_run_in_the_server_gives_what_python_gives(script, args, script_server):
    path, cwd = script
    served = script_server.run([path, *args], cwd=cwd, timeout_s=60)
    alone = subprocess.run([sys.executable, path, *args], cwd=cwd, capture_output=True, text=True, timeout=60)
    assert served.returncode == alone.returncode == {"3": 3, "raise": 1, "message": 1}.get(args[0] if args else "", 0)
    assert served.stdout == alone.stdout and "cwd here name __main__ sibling 7" in served.stdout
    assert served.stdout.endswith("at exit\n")  # the script ends as python ends
    if args == ["raise"]:  # the traceback's frames differ (runpy's), its last line does not
        assert served.stderr.splitlines()[-1] == alone.stderr.splitlines()[-1] == "ValueError: bad value"
        assert served.stderr.startswith("to stderr\nTraceback")
    else:
        assert served.stderr == alone.stderr == "to stderr\n" + ("error: a message\n" if args == ["message"] else "")


def test_code_run_in_the_server_is_python_dash_c(tmp_path, script_server):
    code = "import os, sys; print(sys.argv, repr(sys.path[0]), __name__, os.path.basename(os.getcwd()))"
    served = script_server.run(["-c", code], cwd=tmp_path, timeout_s=60)
    alone = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert served.returncode == alone.returncode == 0
    assert served.stdout == alone.stdout == f"['-c'] '' __main__ {tmp_path.name}\n"


def test_a_timeout_kills_the_script_and_the_server_runs_the_next(script, script_server):
    path, cwd = script
    with pytest.raises(subprocess.TimeoutExpired):
        script_server.run([path, "sleep"], cwd=cwd, timeout_s=2)
    assert script_server.run([path, "5"], cwd=cwd, timeout_s=60).returncode == 5


def test_two_replies_that_arrive_at_once_are_both_read(tmp_path):
    """A fast script's ``pid`` and ``rc`` lines can reach the pipe together: the second is read
    from what was already taken off the pipe, not waited for."""
    import os
    import types

    from script_server import ScriptServer

    read_fd, write_fd = os.pipe()
    client = ScriptServer(str(tmp_path))
    client.proc = types.SimpleNamespace(stdout=os.fdopen(read_fd, "rb"))  # buffered, as a Popen pipe is by default
    os.write(write_fd, b'{"pid": 12}\n{"rc": 3}\n')
    assert client._reply(1.0) == {"pid": 12}
    assert client._reply(1.0) == {"rc": 3}
    with pytest.raises(TimeoutError):
        client._reply(0.1)
    os.close(write_fd)
