"""TorchRL loggers for ``train``: each batch's metrics row, besides ``curves.parquet``.

The ``logger`` config section picks a backend of
:func:`torchrl.record.loggers.get_logger` (csv, tensorboard, wandb, mlflow).
Every finite value of a row is logged under its namespaced name
(``train/...``, ``loss/...``, ``eval/...``, ``time/...``) at step = frames.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pipeline.config import LoggerConfig
from pipeline.errors import ConfigError

STEP_KEYS = ("frames", "batch")  # the step itself, not metrics
_BACKEND_KWARGS = {"wandb": "wandb_kwargs", "mlflow": "mlflow_kwargs"}


class MetricsLogger:
    """A TorchRL ``Logger`` fed one metrics row per batch.

    Parameters
    ----------
    cfg
        The ``logger`` section (``backend: none`` logs nothing).
    default_dir
        Log folder when ``cfg.log_dir`` is null.
    default_name
        Experiment name when ``cfg.exp_name`` is null.

    Raises
    ------
    ConfigError
        The backend's package is not installed (naming what to install).
    """

    def __init__(self, cfg: LoggerConfig, default_dir: Path, default_name: str) -> None:
        self.backend = cfg.backend
        self.log_dir = Path(cfg.log_dir) if cfg.log_dir else default_dir
        self.exp_name = cfg.exp_name or default_name
        self.logger: Any = None
        if cfg.backend == "none":
            return
        from torchrl.record.loggers import get_logger

        extra = ({_BACKEND_KWARGS[cfg.backend]: dict(cfg.options)}
                 if cfg.backend in _BACKEND_KWARGS else {})
        if cfg.options and not extra:
            raise ConfigError(f"logger.options {dict(cfg.options)}: the {cfg.backend} backend "
                              "takes none; use wandb or mlflow, or remove logger.options.")
        self.log_dir.mkdir(parents=True, exist_ok=True)
        try:
            self.logger = get_logger(cfg.backend, str(self.log_dir), self.exp_name, **extra)
        except ImportError as exc:
            package = {"tensorboard": "tensorboard"}.get(cfg.backend, cfg.backend)
            raise ConfigError(f"logger.backend {cfg.backend!r} needs the {package} package "
                              f"({exc}); pip install {package}, or set logger.backend=csv."
                              ) from None

    def log_row(self, row: Mapping[str, float]) -> None:
        """Log one metrics row at ``step = row["frames"]``; non-finite values are skipped."""
        if self.logger is None:
            return
        step = int(row["frames"])
        for name, value in row.items():
            if name not in STEP_KEYS and isinstance(value, int | float) and math.isfinite(value):
                self.logger.log_scalar(name, float(value), step=step)

    def close(self) -> None:
        """Flush and close the backend (TensorBoard writes its event file here)."""
        if self.logger is not None:
            self.logger.close()
