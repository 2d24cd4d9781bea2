"""airground command-line interface: a thin typer adapter over ``pipeline``.

Importing the CLI (typer, rich, pandas) takes a second or two; a Ctrl-C in that
window ends the command with one line and exit 130 instead of a traceback.
``cli.main`` restores Python's own handler once it is imported, and from then on
its error handler reports an interrupt.
"""

from __future__ import annotations

import signal
import sys
import threading


def _interrupted_while_starting(signum: int, frame: object) -> None:
    sys.stderr.write("interrupted while starting: nothing was done.\n")
    raise SystemExit(130)


if threading.current_thread() is threading.main_thread() and \
        signal.getsignal(signal.SIGINT) is signal.default_int_handler:
    signal.signal(signal.SIGINT, _interrupted_while_starting)
