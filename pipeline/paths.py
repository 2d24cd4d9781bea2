"""Paths checked before any work: an input that is not a file, an output that cannot
be written, and text that is not UTF-8 each fail at once with one line.

One rule for every place that writes (the artifacts folder, ``route --out``,
``--geojson``): the path is not a directory (for a file) or a file (for a
folder), no part of it is a file, and the nearest existing folder accepts new
entries (``os.access``: permissions and read-only file systems). Permission
errors met while reading are left to the CLI's one error renderer
(``cli.common.error_line``), which names the path.
"""

from __future__ import annotations

import os
from pathlib import Path

from pipeline.errors import AirgroundError, InputDataError, UsageError


def check_input_file(path: str | Path, what: str, fix: str,
                     error: type[AirgroundError] = InputDataError) -> Path:
    """Refuse an input that is a directory or does not exist, naming it and the fix.

    >>> check_input_file("/", "pairs file", "pass a CSV")
    Traceback (most recent call last):
    ...
    pipeline.errors.InputDataError: pairs file / is a directory, not a file; pass a CSV.
    """
    path = Path(path)
    if path.is_dir():
        raise error(f"{what} {path} is a directory, not a file; {fix}.")
    if not path.is_file():
        raise error(f"{what} {path} does not exist; {fix}.")
    return path


def utf8_problem(path: str | Path) -> str | None:
    """Where a file stops being UTF-8: ``"byte 0xe9 at offset 17 (line 2)"``, else None.

    The offset is counted in the file itself (a parser's own offset may be that of
    a buffer), and the file is decoded in blocks, so big files cost little memory.
    """
    import codecs

    decoder = codecs.getincrementaldecoder("utf-8")()
    offset, line = 0, 1
    with Path(path).open("rb") as handle:
        while block := handle.read(1 << 20):
            try:
                decoder.decode(block)
            except UnicodeDecodeError as exc:
                # the decoder's position is within its pending bytes plus this block
                pending = len(exc.object) - len(block)
                at = offset - pending + exc.start
                line += exc.object[:exc.start].count(b"\n")
                return f"byte 0x{exc.object[exc.start]:02x} at offset {at} (line {line})"
            offset += len(block)
            line += block.count(b"\n")
    try:
        decoder.decode(b"", final=True)
    except UnicodeDecodeError:
        return f"a truncated character at the end (offset {offset})"
    return None


def check_writable(path: str | Path, what: str, *, folder: bool = False,
                   fix: str = "pass another path") -> Path:
    """Refuse a file (or, with ``folder``, a folder) that could not be created or replaced.

    Parameters
    ----------
    path
        The file or folder to be written; it need not exist yet.
    what
        How the message names it ("--out", "artifacts folder").
    folder
        ``path`` is a folder (it may exist); else a file (it must not be a folder).
    fix
        The next action, appended to the message.

    Raises
    ------
    UsageError
        Naming the path and why it cannot be written.
    """
    path = Path(path)
    if folder and path.exists() and not path.is_dir():
        raise UsageError(f"{what} {path} is a file, not a folder; {fix}.")
    if not folder and path.is_dir():
        raise UsageError(f"{what} {path} is a directory, not a file; {fix}.")
    existing = path if folder else path.parent
    existing = existing if str(existing) else Path(".")
    while not existing.exists() and not existing.is_symlink() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise UsageError(f"{what} {path} is under {existing}, which is a file, not a folder; "
                         f"{fix}.")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise UsageError(f"{what} {path} cannot be written: {existing} is not writable "
                         f"(permissions or a read-only disk); {fix}.")
    return path
