"""The command line of the scripts that re-run some episodes of a campaign (``readiness.py``,
``detection_triggered.py``): workers, seeds per scenario (at most the campaign's), the output
file and a smoke mode for the tests."""

from __future__ import annotations

import argparse
import os


def parse_campaign_args(description: str, default_out: str, quick_help: str, max_seeds: int = 20) -> argparse.Namespace:
    """Parse ``--workers --seeds --out --quick``; ``--seeds`` outside 1..max_seeds exits 2 with one line.
    Sets ``RAUKF_GYM_THREADS=1`` (one process per core) unless it is set."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=max_seeds, help=f"seeds per scenario (the campaign's {max_seeds})")
    ap.add_argument("--out", default=default_out)
    ap.add_argument("--quick", action="store_true", help=quick_help)
    args = ap.parse_args()
    if not 1 <= args.seeds <= max_seeds:
        ap.exit(2, f"error: --seeds {args.seeds}: 1 to {max_seeds} (the campaign it is checked against has {max_seeds} per scenario)\n")
    os.environ.setdefault("RAUKF_GYM_THREADS", "1")
    return args
