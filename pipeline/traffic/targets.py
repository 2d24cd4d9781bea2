"""Target times at the destination: draws and how well they were met (issue 11, item 4).

An aircraft with a target (``traffic.target``, :class:`~pipeline.config.TargetTimeConfig`)
should reach its destination at ``target = scheduled + free-flow taxi + slack``: for a
departure its target take-off time at the line-up, for an arrival (``roles: all``) its
in-block time. The slack is drawn per (seed, sample, aircraft), as the execution noise
is (:func:`pipeline.traffic.noise.draw_noise`), so every method flying a sample meets the
same targets, and a part of a traffic has the targets of the whole.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pipeline.config import TargetTimeConfig
from pipeline.traffic.operations import DEPARTURE


def draw_slack(cfg: TargetTimeConfig, samples: Sequence[int] | np.ndarray,
               role: np.ndarray | None, n_aircraft: int) -> np.ndarray:
    """Slack seconds ``[P, N]`` of the aircraft of ``samples`` (NaN: no target).

    ``role`` is the traffic's ``[P, N]`` roles of those samples (None: traffic without
    roles, whose aircraft have a target only with ``roles: all``). Aircraft ``k`` of
    sample ``s`` draws its uniform from ``default_rng([seed, s, k])``.

    >>> cfg = TargetTimeConfig(enabled=True, roles="all", slack_s=(60.0, 120.0))
    >>> a = draw_slack(cfg, [0, 1], None, 2)
    >>> b = draw_slack(cfg, [1], None, 2)
    >>> bool((a[1] == b[0]).all()) and bool(((a >= 60) & (a <= 120)).all())
    True
    """
    samples = np.asarray(samples, np.int64).ravel()
    lo, hi = cfg.slack_s
    u = np.array([[np.random.default_rng([cfg.seed, int(s), k]).random() for k in
                   range(n_aircraft)] for s in samples.tolist()]).reshape(len(samples),
                                                                          n_aircraft)
    slack = lo + (hi - lo) * u
    if not cfg.enabled:
        return np.full_like(slack, np.nan)
    if cfg.roles == "departures":
        has = np.zeros(slack.shape, bool) if role is None else np.asarray(role) == DEPARTURE
        slack = np.where(has, slack, np.nan)
    return slack


def target_figures(arrived_s: np.ndarray, target_s: np.ndarray,
                   tolerance_s: float) -> dict[str, float]:
    """How the aircraft with a target met it (NaN targets are ignored).

    ``arrived_s``: arrival times (NaN: never arrived, counted late). Returns the number
    with a target, the share within ``tolerance_s``, early and late beyond it, and the
    mean and 95th percentile of ``|arrival - target|`` over those that arrived.

    >>> f = target_figures(np.array([100.0, 250.0, np.nan, 5.0]),
    ...                    np.array([130.0, 100.0, 50.0, np.nan]), 60.0)
    >>> f["targets"], f["within_share"], f["late_share"], f["abs_dev_mean_s"]
    (3.0, 0.3333333333333333, 0.6666666666666666, 90.0)
    """
    has = np.isfinite(target_s)
    dev = (arrived_s - target_s)[has]
    got = np.isfinite(dev)
    n = int(has.sum())
    if n == 0:
        return {"targets": 0.0, "within_share": float("nan"), "early_share": float("nan"),
                "late_share": float("nan"), "abs_dev_mean_s": float("nan"),
                "abs_dev_p95_s": float("nan")}
    within = got & (np.abs(np.where(got, dev, 0.0)) <= tolerance_s)
    early = got & (np.where(got, dev, 0.0) < -tolerance_s)
    late = ~got | (np.where(got, dev, 0.0) > tolerance_s)
    absdev = np.abs(dev[got])
    return {"targets": float(n), "within_share": float(within.mean()),
            "early_share": float(early.mean()), "late_share": float(late.mean()),
            "abs_dev_mean_s": float(absdev.mean()) if len(absdev) else float("nan"),
            "abs_dev_p95_s": float(np.percentile(absdev, 95)) if len(absdev) else float("nan")}
