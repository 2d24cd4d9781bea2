"""The annotated junction graph as flat numpy arrays (what the router and the env read).

Rows of ``nodes.parquet`` and ``segments.parquet`` (the annotate-segments
artifact) become arrays indexed by a dense node index and by ``segment_id``.
Segment ``k`` gives two directed states: ``2k`` (u -> v) and ``2k + 1`` (v -> u).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from pipeline.artifacts import Artifact, ArtifactStore
from pipeline.errors import GraphError
from pipeline.stages import ANNOTATE_SEGMENTS

SEGMENT_COLUMNS = ("segment_id", "u", "v", "length_m", "bearing_start_deg", "bearing_end_deg",
                   "curvature_deg")
NODE_COLUMNS = ("node_id", "lat", "lon")


@dataclass(frozen=True)
class Network:
    """Arrays of one junction graph (a multigraph: parallel segments and loops allowed).

    Attributes
    ----------
    node_ids : int64 [N]
        OSM id of each node, by dense node index.
    lat, lon : float64 [N]
    seg_u, seg_v : int64 [S]
        Dense node index of each segment's ends (``segment_id`` is the row).
    length_m, bearing_start_deg, bearing_end_deg, curvature_deg : float64 [S]
        In the u -> v direction.
    oneway : bool [S]
        Only u -> v may be driven.
    speed_limit_kt : float64 [S]
        The segment's own speed limit (``speed_limit_kt`` of annotate-segments: taxiway,
        taxilane, stand link, runway); inf where the table has none.
    nodes, segments : DataFrame
        The tables it was made from (refs, names, kinds, geometry).
    """

    node_ids: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    seg_u: np.ndarray
    seg_v: np.ndarray
    length_m: np.ndarray
    bearing_start_deg: np.ndarray
    bearing_end_deg: np.ndarray
    curvature_deg: np.ndarray
    oneway: np.ndarray
    speed_limit_kt: np.ndarray
    nodes: pd.DataFrame
    segments: pd.DataFrame

    @classmethod
    def from_frames(cls, nodes: pd.DataFrame, segments: pd.DataFrame) -> Network:
        """Build from the two tables, checking columns and ids first.

        Raises
        ------
        GraphError
            Missing columns, non-dense segment ids, or segments naming unknown nodes.
        """
        problems = [f"nodes table lacks {c!r}" for c in NODE_COLUMNS if c not in nodes]
        problems += [f"segments table lacks {c!r}" for c in SEGMENT_COLUMNS if c not in segments]
        if problems:
            raise GraphError("; ".join(problems) + "; re-run `airground annotate-segments`.")
        segments = segments.sort_values("segment_id").reset_index(drop=True)
        if not np.array_equal(segments["segment_id"].to_numpy(), np.arange(len(segments))):
            raise GraphError("segment_id must be 0..S-1; re-run `airground annotate-segments`.")
        node_ids = nodes["node_id"].to_numpy(np.int64)
        if len(np.unique(node_ids)) != len(node_ids):
            raise GraphError("nodes table has duplicate node_id; re-run `airground build-graph`.")
        index = pd.Index(node_ids)
        seg_u = index.get_indexer(segments["u"].to_numpy(np.int64))
        seg_v = index.get_indexer(segments["v"].to_numpy(np.int64))
        if (seg_u < 0).any() or (seg_v < 0).any():
            bad = segments.loc[(seg_u < 0) | (seg_v < 0), "segment_id"].head(5).tolist()
            raise GraphError(f"segments {bad} name nodes missing from the nodes table; "
                             "re-run `airground annotate-segments`.")
        oneway = (segments["oneway"].fillna(False).to_numpy(bool) if "oneway" in segments
                  else np.zeros(len(segments), bool))
        limit = (segments["speed_limit_kt"].to_numpy(float) if "speed_limit_kt" in segments
                 else np.full(len(segments), np.inf))
        limit = np.where(np.isfinite(limit) & (limit > 0), limit, np.inf)
        return cls(
            node_ids=node_ids, lat=nodes["lat"].to_numpy(float), lon=nodes["lon"].to_numpy(float),
            seg_u=seg_u.astype(np.int64), seg_v=seg_v.astype(np.int64),
            length_m=segments["length_m"].to_numpy(float),
            bearing_start_deg=segments["bearing_start_deg"].to_numpy(float) % 360.0,
            bearing_end_deg=segments["bearing_end_deg"].to_numpy(float) % 360.0,
            curvature_deg=segments["curvature_deg"].to_numpy(float),
            oneway=oneway, speed_limit_kt=limit, nodes=nodes.reset_index(drop=True),
            segments=segments,
        )

    @property
    def n_nodes(self) -> int:
        return len(self.node_ids)

    @property
    def n_segments(self) -> int:
        return len(self.seg_u)

    @property
    def n_states(self) -> int:
        return 2 * self.n_segments

    def node_index(self, node_id: int) -> int:
        """Dense index of an OSM node id; GraphError when the graph lacks it."""
        hits = np.flatnonzero(self.node_ids == node_id)
        if len(hits) == 0:
            raise GraphError(f"node {node_id} is not in the graph.")
        return int(hits[0])

    def degree(self) -> np.ndarray:
        """Number of segment ends at each node (a loop counts twice)."""
        return np.bincount(np.concatenate([self.seg_u, self.seg_v]), minlength=self.n_nodes)


def load_network(store: ArtifactStore, ref: str = "latest", *, label: str | None = None
                 ) -> tuple[Network, Artifact]:
    """Load "the graph" (an annotate-segments artifact) by ``latest``, id or path.

    The one graph loader: route, train, validate, simulate, train-multi and the tests
    all read the graph through it.

    Parameters
    ----------
    ref
        ``latest``, an artifact id (or prefix) or an artifact folder.
    label
        Restrict ``latest`` (or an id prefix) to one airport (ICAO).

    Raises
    ------
    ArtifactError
        Missing, corrupt, stale or of another schema version, naming the stage to re-run.
    """
    artifact = resolve_graph(store, ref, label)
    net = Network.from_frames(artifact.read_table("nodes.parquet"),
                              artifact.read_table("segments.parquet"))
    return net, artifact


def resolve_graph(store: ArtifactStore, ref: str = "latest", label: str | None = None
                  ) -> Artifact:
    """The graph artifact :func:`load_network` reads (``latest`` of ``label``, id or path).

    What ``--graph`` with ``--airport`` means in every command (route, endpoints,
    validate, simulate).

    Raises
    ------
    ArtifactError
        Missing, corrupt, stale or of another schema version.
    """
    return store.require_fresh(store.resolve(ANNOTATE_SEGMENTS, ref, label=label))
