"""The rich console every command prints its tables on: full width when stdout is a pipe or a file.

Rich falls back to 80 columns when stdout is not a terminal, which truncates or folds wide tables
(``lanenav evaluate ... | tee log``). Off a terminal the width is ``$COLUMNS`` if set, else
:data:`PIPE_WIDTH`; on a terminal rich measures it as usual.
"""

from __future__ import annotations

import os
import sys
from typing import Any

#: columns assumed when stdout is not a terminal (tables are only as wide as their content)
PIPE_WIDTH = 400


def console(**kwargs: Any):
    """A ``rich.console.Console`` for stdout that never truncates tables when piped."""
    from rich.console import Console

    if "width" not in kwargs and not sys.stdout.isatty():
        cols = os.environ.get("COLUMNS", "")
        kwargs["width"] = int(cols) if cols.isdigit() and int(cols) > 0 else PIPE_WIDTH
    return Console(**kwargs)
