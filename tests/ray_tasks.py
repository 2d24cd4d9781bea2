"""Task functions for the Ray fault tests, in a module that imports nothing heavy.

A Ray worker imports the module of the function it runs; a fresh worker (after one
died or was cancelled) then starts in about a second instead of importing torch.
"""

from __future__ import annotations

import os
import time
from pathlib import Path


def die_or_sleep(marker_dir: str, item: int) -> int:
    """0: return at once; 1: the worker process dies; else sleep 60 s, then leave a marker."""
    if item == 0:
        return 0
    if item == 1:
        os._exit(3)
    time.sleep(60)
    Path(marker_dir, f"done-{item}").touch()
    return item


def pid(_context: object, _item: object) -> int:
    """The process the task ran in."""
    return os.getpid()
