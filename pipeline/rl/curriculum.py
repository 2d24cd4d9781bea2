"""The difficulty coefficient alpha: an episode fails after ``ceil(alpha * SP_nodes)`` steps.

``curriculum.kind``:

- ``constant``: ``alpha_start`` throughout;
- ``linear`` / ``exponential``: from ``alpha_start`` to ``alpha_end`` over
  ``decay_frames`` collected frames (aircraft-steps), then ``alpha_end``;
- ``performance``: starts at ``alpha_start``; once ``window`` episodes have
  finished at the current alpha and their success rate reaches ``threshold``,
  ``alpha <- max(alpha_end, alpha * factor)`` and the window starts afresh.

>>> from pipeline.config import CurriculumConfig
>>> c = Curriculum(CurriculumConfig(kind="linear", decay_frames=100))
>>> c.update(frames=50, successes=[]), c.update(frames=500, successes=[])
(5.5, 1.0)
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Iterable
from typing import Any

from pipeline.config import CurriculumConfig

log = logging.getLogger(__name__)


class Curriculum:
    """Alpha as a function of frames or of recent success (state saved in checkpoints)."""

    def __init__(self, cfg: CurriculumConfig):
        self.cfg = cfg
        self.alpha = cfg.alpha_start
        self._window: deque[bool] = deque(maxlen=cfg.window)

    def update(self, frames: int, successes: Iterable[bool]) -> float:
        """New alpha after ``frames`` frames in total and these finished episodes' outcomes."""
        cfg = self.cfg
        if cfg.kind in ("linear", "exponential"):
            t = min(1.0, frames / cfg.decay_frames)
            if cfg.kind == "linear":
                self.alpha = cfg.alpha_start + t * (cfg.alpha_end - cfg.alpha_start)
            else:
                self.alpha = cfg.alpha_start * (cfg.alpha_end / cfg.alpha_start) ** t
        elif cfg.kind == "performance":
            self._window.extend(bool(s) for s in successes)
            full = len(self._window) == cfg.window
            if full and self.alpha > cfg.alpha_end and self.success_rate() >= cfg.threshold:
                old, self.alpha = self.alpha, max(cfg.alpha_end, self.alpha * cfg.factor)
                log.info("Success rate %.3f over %d episodes: alpha %.2f -> %.2f at %s frames",
                         self.success_rate(), cfg.window, old, self.alpha, f"{frames:,}")
                self._window.clear()
        return self.alpha

    def success_rate(self) -> float:
        """Success rate of the episodes in the window (0 when empty)."""
        return sum(self._window) / len(self._window) if self._window else 0.0

    def state_dict(self) -> dict[str, Any]:
        return {"alpha": self.alpha, "window": list(self._window)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.alpha = float(state["alpha"])
        self._window = deque((bool(s) for s in state["window"]), maxlen=self.cfg.window)
