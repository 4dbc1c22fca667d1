"""The command recorded with a result: one function, so that every record says it alike.

`star train` (pool.json's command), `star eval --record` (an evaluation's), star-bench
(its report) and the baselines' trainer (a network's meta) record the command line that
made the result, shell-quoted on one line: `star train ...` and `python -m star train ...`
both record "star train ...".
"""

from __future__ import annotations

import shlex
import sys
from collections.abc import Sequence


def recorded_command(prog: str | None, argv: Sequence[str] | None = None) -> str:
    """`prog` and its arguments (`argv`, by default this process's, sys.argv[1:]) as one
    shell-quoted line; with prog None, this process's own command line (sys.argv: a
    script that calls star.learning.pool_run.train_pool, say)."""
    if prog is None:
        return shlex.join(sys.argv)
    args = list(sys.argv[1:] if argv is None else argv)
    return f"{prog} {shlex.join(args)}" if args else prog


__all__ = ["recorded_command"]
