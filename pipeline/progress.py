"""The progress callback that long library steps accept (the CLI draws it)."""

from __future__ import annotations

from typing import Any, Protocol


class ProgressCallback(Protocol):
    """``callback(description, completed, total=None, **fields)``; fields are shown as text."""

    def __call__(self, description: str, completed: float, total: float | None = None,
                 **fields: Any) -> None: ...


def no_progress(description: str, completed: float, total: float | None = None,
                **fields: Any) -> None:
    """The default callback: does nothing."""
