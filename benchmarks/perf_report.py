"""results/perf.md is shared by several benchmark scripts: each owns one ``## section``."""

from __future__ import annotations

import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from raukf_gym.atomic import write_text_atomic  # noqa: E402

HEADER = "# Performance\n\nEach section was written by the command it names; rerun it to refresh that section.\n"


def update_section(path: str, title: str, body: str) -> None:
    """Replace (or append) section ``## title`` of ``path`` with ``body``, atomically."""
    text = open(path).read() if os.path.exists(path) else HEADER
    block = f"## {title}\n\n{body.rstrip()}\n"
    pattern = re.compile(rf"^## {re.escape(title)}\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(text):
        text = pattern.sub(lambda _: block + "\n", text)
    else:
        text = text.rstrip() + "\n\n" + block
    write_text_atomic(path, text.rstrip() + "\n")
