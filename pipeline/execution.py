"""The one executor: run a function over items in this process or as Ray tasks.

Every fan-out of the pipeline (validate: one task per airport; the traffic
experiment: one task per chunk of samples; ``train --seeds``: one task per
seed) goes through :func:`map_tasks`, with ``execution.engine`` deciding
where it runs:

- ``local`` (default): in order, in this process; Ray is not imported;
- ``ray``: one Ray task per item (a local Ray is started when
  ``execution.address`` is null, else the cluster is joined), results
  gathered in the driver in the items' order.

Both engines call the same function on the same items, so they return the
same values; the callers write the one artifact from them in the driver.
An exception raised by an item (or a Ray worker that died) is captured as
that item's :class:`Outcome` and does not lose the others. Ctrl-C
(``KeyboardInterrupt``) cancels the Ray tasks still running and propagates,
so the caller's artifact writer leaves nothing behind.

>>> from pipeline.config import ExecutionConfig
>>> [o.value for o in map_tasks(lambda ctx, x: ctx * x, [1, 2, 3], ExecutionConfig(), context=10)]
[10, 20, 30]
>>> map_tasks(lambda ctx, x: 1 // x, [0], ExecutionConfig())[0].error
'ZeroDivisionError: integer division or modulo by zero'
"""

from __future__ import annotations

import logging
import os
import pickle
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from pipeline.config import ExecutionConfig
from pipeline.errors import AirgroundError, UsageError

log = logging.getLogger(__name__)

T = TypeVar("T")
DoneCallback = Callable[[int, int], None]  # (items finished, items in all)

RAY_INSTALL = "pip install -e '.[ray]'"


@dataclass(frozen=True)
class Outcome(Generic[T]):
    """What one item gave: its value, or the one-line error it failed with.

    ``exception`` is the original exception when it could travel back from the
    worker (re-raised by callers that have nothing else to report).
    """

    value: T | None = None
    error: str | None = None
    exception: BaseException | None = None

    @property
    def ok(self) -> bool:
        return self.error is None

    def get(self) -> T:
        """The value; the item's exception (or an :class:`AirgroundError`) when it failed."""
        if self.error is not None:
            raise self.exception or AirgroundError(self.error)
        return self.value  # type: ignore[return-value]


def error_line(exc: BaseException) -> str:
    """The one line an item's failure is reported with.

    >>> error_line(ValueError("bad value"))
    'ValueError: bad value'
    """
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    if isinstance(exc, AirgroundError):
        return text or type(exc).__name__
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def run_item(fn: Callable[[Any, Any], T], context: Any, item: Any) -> Outcome[T]:
    """Call ``fn(context, item)``, capturing an exception as the item's outcome."""
    try:
        return Outcome(value=fn(context, item))
    except Exception as exc:
        log.warning("task %s failed: %s", getattr(item, "label", repr(item)), error_line(exc))
        return Outcome(error=error_line(exc), exception=_travels(exc))


def map_tasks(fn: Callable[[Any, Any], T], items: Sequence[Any], execution: ExecutionConfig,
              *, context: Any = None, on_done: DoneCallback | None = None
              ) -> list[Outcome[T]]:
    """``[fn(context, item) for item in items]`` on the configured engine, errors captured.

    Parameters
    ----------
    fn
        A module-level function (Ray workers import it by name) of ``(context, item)``.
    items
        The work items, small and picklable (artifact paths, seeds, index ranges).
    execution
        The ``execution`` config section.
    context
        What every item shares (put once into Ray's object store): config, artifact
        paths, a prepared graph.
    on_done
        Called in the driver with ``(finished, total)`` after each item.

    Returns
    -------
    list[Outcome]
        One per item, in the items' order.

    Raises
    ------
    UsageError
        ``engine: ray`` without Ray installed, or a cluster that cannot be reached.
    KeyboardInterrupt
        Ctrl-C: the Ray tasks not yet finished are cancelled first.
    """
    done = on_done or (lambda finished, total: None)
    if execution.engine == "local":
        outcomes = []
        for i, item in enumerate(items):
            outcomes.append(run_item(fn, context, item))
            done(i + 1, len(items))
        return outcomes
    return _map_ray(fn, items, execution, context, done)


def connect(execution: ExecutionConfig) -> Any:
    """The ``ray`` module, initialised: a local Ray (no address) or the given cluster.

    A Ray already initialised in this process (a test's, a notebook's) is used as it is.

    Raises
    ------
    UsageError
        Ray is not installed, or the cluster at ``execution.address`` cannot be reached.
    """
    try:
        import ray
    except ImportError:
        raise UsageError(f"execution.engine=ray needs Ray, which is not installed; run "
                         f"`{RAY_INSTALL}` or set execution.engine=local.") from None
    if ray.is_initialized():
        return ray
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        if execution.address is None:
            ray.init(num_cpus=execution.num_cpus, include_dashboard=False,
                     configure_logging=False)
            log.info("Started a local Ray with %s CPUs", ray.cluster_resources().get("CPU"))
        else:
            ray.init(address=execution.address, configure_logging=False)
            log.info("Joined Ray at %s (%s CPUs)", execution.address,
                     ray.cluster_resources().get("CPU"))
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = execution.address or "a local Ray"
        raise UsageError(f"could not start or join {where} ({error_line(exc)}); check "
                         "execution.address (`ray status` on the head node) or set "
                         "execution.engine=local.") from None
    return ray


def _map_ray(fn: Callable[[Any, Any], T], items: Sequence[Any], execution: ExecutionConfig,
             context: Any, done: DoneCallback) -> list[Outcome[T]]:
    ray = connect(execution)
    from ray.exceptions import RayError

    remote = ray.remote(num_cpus=1, max_retries=execution.max_retries)(run_item)
    shared = ray.put(context)
    refs = [remote.remote(fn, shared, item) for item in items]
    index = {ref: i for i, ref in enumerate(refs)}
    outcomes: list[Outcome[T] | None] = [None] * len(refs)
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                try:
                    outcomes[index[ref]] = ray.get(ref)
                except RayError as exc:  # the worker died (after its retries), or was lost
                    line = f"Ray task failed: {error_line(exc)}"
                    log.warning("task %r: %s", items[index[ref]], line)
                    outcomes[index[ref]] = Outcome(error=line)
                done(len(refs) - len(pending), len(refs))
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        log.warning("Interrupted: cancelled %d Ray tasks", len(pending))
        raise
    return [o for o in outcomes if o is not None]


def _travels(exc: BaseException) -> BaseException | None:
    """The exception itself when it pickles (it must cross from a Ray worker), else None."""
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:
        return None
    return exc


__all__ = ["Outcome", "connect", "error_line", "map_tasks", "run_item"]
