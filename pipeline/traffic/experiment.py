"""Seeded traffic samples (docs/design.md §8).

A traffic sample is ``N`` aircraft, each with a departure node, a destination
node and a scheduled start drawn uniformly in ``[0, simulate.horizon_s)``.
``pairs="operational"`` (the default) draws half departures (a stand or gate
to a departure runway's line-up entry) and half arrivals (an arrival runway's
exit to a stand or gate), with the runway each uses
(:mod:`pipeline.traffic.operations`); ``"random"`` draws (departure,
destination) uniformly among all reachable node pairs (unlike validation,
which draws a pool of destinations first, then departures for them). Every
pair is reachable under the cost model. The same seed draws the same traffic
whatever flies it (paired comparisons); how it is flown is
:mod:`pipeline.traffic.zone_experiment`'s.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from pipeline.config import SimulateConfig
from pipeline.errors import GraphError
from pipeline.router import RouteTable

if TYPE_CHECKING:
    from pipeline.traffic.operations import RunwayOps
    from pipeline.traffic.zones import ConflictZones

DEPARTURE_KINDS = ("stand", "gate")


@dataclass(frozen=True)
class Traffic:
    """Traffic samples: dense origin, destination and scheduled start, each ``[S, N]``.

    ``role`` and ``runway`` (``[S, N]``, operational traffic only): departure,
    arrival or neither (:mod:`pipeline.traffic.operations`) and the designator
    index (into ``runways``) each aircraft uses, -1 for none.
    """

    origin: np.ndarray
    destination: np.ndarray
    scheduled_s: np.ndarray
    role: np.ndarray | None = None
    runway: np.ndarray | None = None
    runways: tuple[str, ...] = ()
    refs: tuple[str, ...] = ()

    @property
    def n_samples(self) -> int:
        return self.origin.shape[0]

    @property
    def n_aircraft(self) -> int:
        return self.origin.shape[1]

    def samples(self, lo: int, hi: int) -> Traffic:
        """Samples ``[lo, hi)``."""
        role = None if self.role is None else self.role[lo:hi]
        runway = None if self.runway is None else self.runway[lo:hi]
        return Traffic(self.origin[lo:hi], self.destination[lo:hi], self.scheduled_s[lo:hi],
                       role, runway, self.runways, self.refs)

    def ops(self, zones: ConflictZones, s: int, sim: SimulateConfig) -> RunwayOps | None:
        """The runway use of sample ``s`` (:class:`~pipeline.traffic.operations.RunwayOps`),
        None for traffic without runways."""
        from pipeline.traffic.operations import RunwayOps

        if self.role is None or self.runway is None:
            return None
        return RunwayOps.of(zones, self.role[s], self.runway[s], self.refs, self.scheduled_s[s],
                            sim)


def draw_traffic(routes: RouteTable, n_aircraft: int, n_samples: int,
                 sim: SimulateConfig, seed: int | None = None) -> Traffic:
    """Seeded samples of reachable pairs and start times (see module doc).

    ``random`` pairs are uniform over every reachable (departure, destination)
    pair, not validation's destination-first pool (``validate.destination_pool``).
    ``operational``: even aircraft are departures (a uniform reachable (stand or
    gate, departure runway) pair, ending at its line-up entry), odd ones arrivals
    (a uniform reachable (arrival runway exit, stand or gate) pair), arrivals on one
    runway spaced ``landing_s`` apart (:mod:`pipeline.traffic.operations`).

    Raises
    ------
    GraphError
        The graph has no reachable pair of the asked kind.
    ConfigError
        Operational traffic on runways the graph lacks.
    """
    from pipeline.traffic.operations import ARRIVAL, DEPARTURE, runway_setup, space_arrivals

    rng = np.random.default_rng(sim.seed if seed is None else seed)
    reach = np.isfinite(routes.reach_cost)
    shape = (n_samples, n_aircraft)
    total = n_aircraft * n_samples
    if sim.pairs != "operational":
        allowed = np.argwhere(reach)
        if len(allowed) == 0:
            raise GraphError("the graph has no reachable pair; check the graph.")
        pairs = allowed[rng.integers(0, len(allowed), total)]
        start = rng.uniform(0.0, sim.horizon_s, shape) if sim.horizon_s > 0 else np.zeros(shape)
        return Traffic(pairs[:, 0].reshape(shape), pairs[:, 1].reshape(shape), start)
    setup = runway_setup(routes.graph, sim)
    kinds = routes.graph.net.nodes.get("kind", pd.Series([""] * routes.graph.net.n_nodes))
    gates = np.flatnonzero(kinds.isin(DEPARTURE_KINDS).to_numpy())
    out_cand = np.array([(g, setup.entry[r], r) for r in setup.departure for g in gates
                         if reach[g, setup.entry[r]]], np.int64).reshape(-1, 3)
    in_cand = np.array([(x, g, r) for r in setup.arrival for x in setup.exits[r] for g in gates
                        if reach[x, g]], np.int64).reshape(-1, 3)
    if len(out_cand) == 0 or len(in_cand) == 0:
        raise GraphError("the graph has no stand or gate that reaches a departure runway and "
                         "is reached from an arrival runway's exit; set simulate.*_runways or "
                         "use simulate.pairs=random.")
    which = np.arange(total) % 2
    rows = np.empty((total, 3), np.int64)
    for k, cand in enumerate((out_cand, in_cand)):
        pick = which == k
        rows[pick] = cand[rng.integers(0, len(cand), int(pick.sum()))]
    start = rng.uniform(0.0, sim.horizon_s, shape) if sim.horizon_s > 0 else np.zeros(shape)
    role = np.where(which == 0, DEPARTURE, ARRIVAL).astype(np.int8).reshape(shape)
    runway = rows[:, 2].reshape(shape)
    start = space_arrivals(start, role, runway, sim.landing_s)
    return Traffic(rows[:, 0].reshape(shape), rows[:, 1].reshape(shape), start, role, runway,
                   setup.names, setup.refs)
