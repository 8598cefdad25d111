"""benchmarks/campaign_args.py's command line of the development scripts (flatline.py,
innovation_select.py, learned_select.py): bad input is one line and exit 2."""

from __future__ import annotations

import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from benchmarks.campaign_args import parse_dev_args  # noqa: E402


def _parse(monkeypatch, *argv: str):
    monkeypatch.setattr(sys, "argv", ["script.py", *argv])
    return parse_dev_args("a script", "out.md", "a smoke run", lambda ap: ap.add_argument("--first"))


def test_the_defaults_the_extra_argument_and_the_thread_count(monkeypatch):
    monkeypatch.delenv("RAUKF_GYM_THREADS", raising=False)
    ap, args = _parse(monkeypatch, "--first", "x", "--quick")
    assert (args.workers, args.out, args.first, args.quick) == (2, "out.md", "x", True) and ap.get_default("out") == "out.md"
    assert os.environ["RAUKF_GYM_THREADS"] == "1"


@pytest.mark.parametrize("argv,message", [(("--workers", "0"), "error: --workers 0: at least 1"), (("--out", "{dir}"), "error: --out {dir}: a folder; give a file")])
def test_bad_input_is_one_line_and_exit_2(monkeypatch, capsys, tmp_path, argv, message):
    argv = tuple(a.format(dir=tmp_path) for a in argv)
    with pytest.raises(SystemExit) as exc:
        _parse(monkeypatch, *argv)
    assert exc.value.code == 2
    assert capsys.readouterr().err.splitlines() == [message.format(dir=tmp_path)]
