"""Hidden-Markov-model map matching of one flight onto the directed-segment graph.

Hidden states are *candidates*: a directed segment (a state of
:class:`pipeline.cost_model.StateGraph`) and a position along it, for every
segment within ``match.radius_m`` of a report (the ``max_candidates`` nearest
segments, both driving directions that are enabled). Following Newson & Krumm
(2009):

- emission: Gaussian in the distance from the report to the candidate,
  ``log p = -0.5 (d / sigma_m)^2``;
- transition from ``(a, p)`` to ``(b, q)``: ``log p = -|r - g| / beta_m``,
  with ``g`` the straight distance between the two reports and ``r`` the
  distance driven: ``q - p`` on the same state (backward jitter up to
  ``backward_m`` counts as 0, more is priced as distance), else
  ``(len(a) - p) + D(a, b) + q``, where ``D`` is the shortest distance from
  the end of ``a`` to the start of ``b`` over the *allowed transitions* of the
  state graph (no U-turn, no turn over ``max_turn_deg`` except the apron
  manoeuvres, no one-way backwards: the cost model's own rules). A transition
  farther than ``max_speed_kt * dt + 2 radius_m`` is impossible.

Viterbi picks the most likely candidate sequence. When no transition links
two consecutive reports (bad data, or a move the turn rules forbid), the chain
*breaks*: the next report starts a new piece from its emission alone, and the
break is counted in the match quality. Reports with no segment in reach are
left out (counted as unmatched).

The driven path fills the states between consecutive matched states with the
shortest allowed connection (predecessors of the same Dijkstra).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from pipeline.config import MatchConfig
from pipeline.cost_model import KNOT_M_S, StateGraph
from pipeline.geo import local_xy
from pipeline.match.roll import roll_signature
from pipeline.match.tracks import Flight
from pipeline.traffic.trajectory import Polylines

PIECE_M = 20.0  # polyline pieces are cut to at most this length for the candidate search
STILL_KT = 3.0  # a report with a ground speed at or over this is moving (stationary periods)


@dataclass(frozen=True)
class Matched:
    """The Viterbi result of one flight.

    Attributes
    ----------
    point : int64 [M]
        Index of each matched report in the flight (unmatched ones are left out).
    state : int64 [M]; pos_m : float64 [M]
        Matched directed segment of each report and the position along it (metres
        from its tail, in the state's driving direction).
    dist_m : float64 [M]
        Distance from the report to its matched position.
    xy : float64 [M, 2]
        Matched position in the local metric frame of the polylines.
    piece : int64 [M]
        Piece of each report (a break starts a new piece).
    path : int64 [K]
        Driven states in order (consecutive states of one piece chain head to tail).
    path_piece : int64 [K]
        Piece of each driven state.
    path_index : int64 [M]
        Index into ``path`` of each report's matched state.
    n_points, n_unmatched, n_breaks : int
    """

    point: np.ndarray
    state: np.ndarray
    pos_m: np.ndarray
    dist_m: np.ndarray
    xy: np.ndarray
    piece: np.ndarray
    path: np.ndarray
    path_piece: np.ndarray
    path_index: np.ndarray
    n_points: int
    n_unmatched: int
    n_breaks: int


def movement_graph(graph: StateGraph) -> StateGraph:
    """The state graph of what an aircraft can *drive*, for matching real movements.

    The take-off and landing rolls run along runways, which a routing rule against
    taxiing along a runway (``route.runway_backtrack``, where the config has it)
    would forbid: that rule is lifted here; every other rule of the cost model stays.
    The states are the same as ``graph``'s (they depend on the network only).
    """
    if getattr(graph.params, "runway_backtrack", "allow") == "allow":
        return graph
    return StateGraph.build(graph.net, graph.params.model_copy(
        update={"runway_backtrack": "allow"}))


@dataclass(frozen=True)
class _Groups:
    """Stationary groups of a flight's reports: id per report, mean position, time span."""

    id: np.ndarray
    count: np.ndarray
    xy: np.ndarray
    t_first: np.ndarray
    t_last: np.ndarray

    @classmethod
    def of(cls, xy: np.ndarray, flight: Flight, radius_m: float) -> _Groups:
        group = still_groups(xy, flight.groundspeed_kt, radius_m)
        n = int(group[-1]) + 1
        count = np.bincount(group, minlength=n)
        mean = np.column_stack([np.bincount(group, xy[:, k], n) / count for k in (0, 1)])
        t_first, t_last = np.full(n, np.inf), np.full(n, -np.inf)
        np.minimum.at(t_first, group, flight.t)
        np.maximum.at(t_last, group, flight.t)
        return cls(group, count, mean, t_first, t_last)

    def track(self, flight: Flight) -> np.ndarray:
        """The ground track of each group: its report's where it has one report that is
        not reported still (a standing aircraft's track is noise), else NaN."""
        out = np.full(len(self.count), np.nan)
        alone = (self.count[self.id] == 1) & ~(flight.groundspeed_kt < STILL_KT)
        out[self.id[alone]] = flight.track[alone]
        return out


class Matcher:
    """Candidate search, line-graph distances and Viterbi for one graph (reusable)."""

    def __init__(self, graph: StateGraph, cfg: MatchConfig | None = None):
        self.graph = graph
        self.cfg = cfg or MatchConfig()
        self.lines = Polylines.of(graph)
        segments = graph.net.segments
        self.runway = ((segments["aeroway"] == "runway").to_numpy() if "aeroway" in segments
                       else np.zeros(graph.net.n_segments, bool))
        self._pieces()
        n = graph.n_states
        src = np.repeat(np.arange(n), np.diff(graph.trans_ptr))
        # edge a -> b weighs len(b) + turn_m_per_deg * theta (apron manoeuvres: no turn
        # term); a tiny floor keeps zero-length segments as edges
        limited = graph.turn_limited(src, graph.trans_dst)
        weight = np.maximum(graph.length_m[graph.trans_dst]
                            + self.cfg.turn_m_per_deg * graph.trans_theta * limited, 1e-6)
        self.line_graph = csr_matrix((weight, (src, graph.trans_dst)), shape=(n, n))

    def _pieces(self) -> None:
        """Polyline pieces of at most PIECE_M, plus a stub past every dead end.

        A stub (``radius_m`` long, in the direction of the segment's last piece) maps
        to the dead-end node itself: an aircraft parked at a stand is often reported a
        few metres past the node, which must not count as distance from the segment.
        """
        lines, seg_ids, net = self.lines, [], self.graph.net
        dead = net.degree() == 1
        a_list, b_list, s0_list, along_list, sign_list = [], [], [], [], []
        for k in range(net.n_segments):
            lo, hi = lines.offset[k], lines.offset[k + 1]
            xy, cum = lines.xy[lo:hi], lines.cum[lo:hi]
            if len(xy) < 2:
                xy, cum = np.vstack([xy, xy]), np.r_[cum, cum]
            for i in range(len(xy) - 1):
                n_cut = max(1, int(np.ceil((cum[i + 1] - cum[i]) / PIECE_M)))
                f = np.linspace(0.0, 1.0, n_cut + 1)
                pts = xy[i] + f[:, None] * (xy[i + 1] - xy[i])
                a_list.append(pts[:-1])
                b_list.append(pts[1:])
                s0_list.append(cum[i] + f[:-1] * (cum[i + 1] - cum[i]))
                along_list.append(np.full(n_cut, 1.0))
                sign_list.append(np.ones(n_cut))
                seg_ids.append(np.full(n_cut, k, np.int64))
            for end, inner, at in ((0, 1, 0.0), (-1, -2, cum[-1])):
                node = net.seg_u[k] if end == 0 else net.seg_v[k]
                step = xy[end] - xy[inner]
                norm = float(np.hypot(*step))
                if not dead[node] or norm < 1e-6:
                    continue
                a_list.append(xy[end][None])
                b_list.append((xy[end] + step / norm * self.cfg.radius_m)[None])
                s0_list.append(np.array([at]))
                along_list.append(np.zeros(1))  # the whole stub is the node
                sign_list.append(np.array([1.0 if end else -1.0]))  # u's stub points back
                seg_ids.append(np.array([k], np.int64))
        self.piece_a = np.concatenate(a_list)
        self.piece_b = np.concatenate(b_list)
        self.piece_s0 = np.concatenate(s0_list)
        self.piece_seg = np.concatenate(seg_ids)
        self.piece_len = np.hypot(*(self.piece_b - self.piece_a).T)
        self.piece_along = self.piece_len * np.concatenate(along_list)
        ahead = (self.piece_b - self.piece_a) * np.concatenate(sign_list)[:, None]
        # driving direction u -> v of each piece, degrees clockwise from north (x east)
        self.piece_bearing = np.degrees(np.arctan2(ahead[:, 0], ahead[:, 1])) % 360.0
        # pieces of segment k are piece_ptr[k]:piece_ptr[k + 1] (built in segment order)
        self.piece_ptr = np.r_[0, np.cumsum(np.bincount(self.piece_seg,
                                                        minlength=net.n_segments))]
        poly_len = np.array([lines.cum[lines.offset[k + 1] - 1]
                             for k in range(self.graph.net.n_segments)])
        # polyline metres (local projection) -> the graph's segment metres (sphere)
        self.scale = np.where(poly_len > 0, self.graph.net.length_m / np.maximum(poly_len, 1e-9),
                              1.0)
        self.tree = cKDTree((self.piece_a + self.piece_b) / 2.0)
        self.half_max = float(self.piece_len.max(initial=0.0)) / 2.0

    # ------------------------------------------------------------------------ candidates

    def xy_of(self, flight: Flight) -> np.ndarray:
        """Reports in the local metric frame of the graph's polylines."""
        return local_xy(flight.lat, flight.lon, self.lines.lat0, self.lines.lon0)

    def candidates(self, xy: np.ndarray, track: np.ndarray | None = None
                   ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
        """Per report: candidate states, positions along them, distances, matched xy.

        With ``track`` (the reported ground track of each report, degrees; NaN: none),
        a candidate whose driving direction differs from it by ``delta`` is penalised
        ``kappa (1 - cos delta)`` in log-likelihood (a von Mises density with
        ``kappa = 1 / heading_sigma_deg^2`` in radians), carried in the distance as
        the runway prior is (:meth:`_runway_prior`).
        """
        cfg, graph = self.cfg, self.graph
        if track is None or cfg.heading_sigma_deg == 0:
            track = np.full(len(xy), np.nan)
        hits = self.tree.query_ball_point(xy, cfg.radius_m + self.half_max)
        out = []
        for i, near in enumerate(hits):
            if not near:
                out.append(_empty())
                continue
            near = np.asarray(near, np.int64)
            a, b = self.piece_a[near], self.piece_b[near]
            ab = b - a
            t = np.clip(((xy[i] - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-18), 0, 1)
            proj = a + t[:, None] * ab
            d = np.hypot(*(xy[i] - proj).T)
            seg = self.piece_seg[near]
            order = np.lexsort((d, seg))
            first = np.r_[True, seg[order][1:] != seg[order][:-1]]
            keep = order[first]
            keep = keep[d[keep] <= cfg.radius_m]
            if len(keep) == 0:
                out.append(_empty())
                continue
            k = seg[keep]
            s = (self.piece_s0[near][keep] + t[keep] * self.piece_along[near][keep]) * self.scale[k]
            s = np.minimum(s, graph.net.length_m[k])
            states = np.concatenate([2 * k, 2 * k + 1])
            pos = np.concatenate([s, graph.net.length_m[k] - s])
            dist = np.concatenate([d[keep], d[keep]])
            if np.isfinite(track[i]):
                bearing = self.piece_bearing[near][keep]
                dist = np.hypot(dist, self._heading_m(np.r_[bearing, bearing + 180.0],
                                                      float(track[i])))
            pxy = np.concatenate([proj[keep], proj[keep]])
            # the max_candidates segments whose likelier enabled direction is likeliest
            ok = graph.enabled[states]
            score = np.where(ok, dist, np.inf).reshape(2, -1).min(axis=0)
            chosen = np.zeros(len(keep), bool)
            chosen[np.argsort(score, kind="stable")[:cfg.max_candidates]] = True
            ok &= np.r_[chosen, chosen]
            out.append((states[ok], pos[ok], dist[ok], pxy[ok]))
        return out

    def _heading_m(self, bearing: np.ndarray, track: float) -> np.ndarray:
        """The heading penalty as a distance: ``-0.5 (m / sigma)^2 = -kappa (1 - cos)``."""
        kappa = 1.0 / np.radians(self.cfg.heading_sigma_deg) ** 2
        return self.cfg.sigma_m * np.sqrt(2.0 * kappa * (1.0 - np.cos(np.radians(bearing
                                                                                 - track))))

    # ------------------------------------------------------------------------ matching

    def match(self, flight: Flight) -> Matched:
        """Map-match one flight (see the module doc).

        Reports of a stationary period (:func:`still_groups`) enter the HMM as one
        report at their mean position: otherwise a parked aircraft's noise would slide
        freely along any segment passing the stand, which a stand at a segment's end
        cannot absorb. Afterwards a stationary period of 3 reports or more keeps its
        one matched position; every other report is placed on the path by itself.
        """
        xy = self.xy_of(flight)
        groups = _Groups.of(xy, flight, 3.0 * self.cfg.sigma_m)
        cands = self.candidates(groups.xy, groups.track(flight))
        reps = np.array([i for i, c in enumerate(cands) if len(c[0])], np.int64)
        if len(reps) == 0:
            return _nothing(flight.n_points)
        cands = [cands[i] for i in reps]
        fed = _thin(groups.xy[reps], groups.count[reps], 2.0 * self.cfg.sigma_m)
        cands, every, reps = [cands[i] for i in fed], reps, reps[fed]
        dt = np.r_[0.0, groups.t_first[reps[1:]] - groups.t_last[reps[:-1]]]
        fast = self._fast(groups.xy[reps], groups.t_first[reps], groups.t_last[reps],
                          groups.id, flight, reps)
        cands = [self._runway_prior(c, f) for c, f in zip(cands, fast, strict=True)]
        choice, piece, pred, row_of, _ = self.decode(cands, dt, groups.xy[reps])
        state = np.array([cands[i][0][c] for i, c in enumerate(choice)], np.int64)
        path, path_piece, path_index = self._path(state, piece, pred, row_of)
        return self._expand(xy, flight, groups, every, fed, cands, choice, path, path_piece,
                            path_index, int(piece[-1]))

    def decode(self, cands: list, dt: np.ndarray, xy: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """Viterbi over given candidates (see the module doc).

        Parameters
        ----------
        cands
            Per report: ``(states, positions, distances, matched xy)`` as
            :meth:`candidates` gives them.
        dt
            Seconds between each report and the one before (``dt[0]`` unused).
        xy
            The reports, local metres.

        Returns
        -------
        choice, piece, pred, row_of, log_likelihood
            The chosen candidate of each report, its piece (a break starts a new one),
            the Dijkstra predecessors (rows ``row_of[state]``) to fill the path, and the
            log-likelihood of the choice (of the last piece when the chain broke).
        """
        sources = np.unique(np.concatenate([c[0] for c in cands]))
        dist, pred = self._distances(sources, dt, cands)
        row_of = np.full(self.graph.n_states, -1, np.int64)
        row_of[sources] = np.arange(len(sources))
        choice, piece, best = self._viterbi(cands, dt, xy, dist, row_of)
        return choice, piece, pred, row_of, best

    def _expand(self, xy: np.ndarray, flight: Flight, groups: _Groups, reps: np.ndarray,
                fed: np.ndarray, cands: list, choice: np.ndarray, path: np.ndarray,
                path_piece: np.ndarray, path_index: np.ndarray, n_breaks: int) -> Matched:
        """From matched groups back to every report (see :meth:`match`).

        ``reps`` are the groups with candidates, ``fed`` those the HMM saw (a thinned
        group is placed near the path index of the last fed one before it).
        """
        fed_rank = np.cumsum(np.isin(np.arange(len(reps)), fed)) - 1
        kept = np.full(len(groups.count), -1, np.int64)
        kept[reps] = np.maximum(fed_rank, 0)
        points = np.flatnonzero(kept[groups.id] >= 0)
        k = kept[groups.id[points]]
        index, pos, mxy = self._own_positions(xy[points], path, path_piece, path_index[k])
        parked = groups.count[groups.id[points]] >= 3
        group_pos = np.array([cands[i][1][c] for i, c in enumerate(choice)])
        group_xy = np.array([cands[i][3][c] for i, c in enumerate(choice)]).reshape(-1, 2)
        index[parked], pos[parked] = path_index[k[parked]], group_pos[k[parked]]
        mxy[parked] = group_xy[k[parked]]
        return Matched(
            point=points, state=path[index], pos_m=pos,
            dist_m=np.hypot(*(xy[points] - mxy).T), xy=mxy, piece=path_piece[index],
            path=path, path_piece=path_piece, path_index=index,
            n_points=flight.n_points, n_unmatched=flight.n_points - len(points),
            n_breaks=n_breaks,
        )

    def _own_positions(self, xy: np.ndarray, path: np.ndarray, path_piece: np.ndarray,
                       index: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each report's own place on the path: the nearest of its group's matched state
        and that state's neighbours on the path (same piece), so timing keeps every
        report's information while the HMM saw the group as one report."""
        best_d = np.full(len(xy), np.inf)
        out_i, out_pos, out_xy = index.copy(), np.zeros(len(xy)), np.zeros((len(xy), 2))
        for shift in (0, -1, 1, 2, 3):
            j = np.clip(index + shift, 0, len(path) - 1)
            same = path_piece[j] == path_piece[index]
            pos, pxy, d = self._project(xy, path[j])
            better = same & (d < best_d - 1e-9)
            best_d[better] = d[better]
            out_i[better], out_pos[better], out_xy[better] = j[better], pos[better], pxy[better]
        return out_i, out_pos, out_xy

    def _project(self, xy: np.ndarray, states: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position along each state (from its tail), projected point and distance.

        Every (report, piece of its segment) pair at once; the nearest piece wins.
        """
        k = states // 2
        lo, n = self.piece_ptr[k], self.piece_ptr[k + 1] - self.piece_ptr[k]
        row = np.repeat(np.arange(len(xy)), n)
        piece = lo[row] + np.arange(len(row)) - np.repeat(np.cumsum(n) - n, n)
        a, ab = self.piece_a[piece], self.piece_b[piece] - self.piece_a[piece]
        t = np.clip(((xy[row] - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-18), 0, 1)
        proj = a + t[:, None] * ab
        d = np.hypot(*(xy[row] - proj).T)
        order = np.lexsort((d, row))
        best = order[np.r_[0, np.cumsum(n)[:-1]]]  # first (nearest) pair of each report
        along = self.piece_s0[piece[best]] + t[best] * self.piece_along[piece[best]]
        pos = np.minimum(along * self.scale[k], self.graph.net.length_m[k])
        reverse = states % 2 == 1
        pos[reverse] = self.graph.length_m[states[reverse]] - pos[reverse]
        return pos, proj[best], d[best]

    def _reach_m(self, dt: np.ndarray) -> np.ndarray:
        return self.cfg.max_speed_kt * KNOT_M_S * np.maximum(dt, 0.0) + 2.0 * self.cfg.radius_m

    def _distances(self, sources: np.ndarray, dt: np.ndarray, cands: list
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Bounded line-graph Dijkstra from every candidate state, ``[len(sources), 2S]``.

        Each source needs distances up to the reach of the steps it starts from plus
        the longest candidate it may lead to; sources are searched in groups of
        similar bound (a roll's long steps do not make every search long).
        """
        need = np.zeros(len(sources))
        where = {int(state): i for i, state in enumerate(sources)}
        for i in range(1, len(cands)):
            bound = float(self._reach_m(dt[i])) + float(self.graph.length_m[cands[i][0]].max())
            rows = [where[int(state)] for state in cands[i - 1][0]]
            need[rows] = np.maximum(need[rows], bound)
        dist = np.full((len(sources), self.graph.n_states), np.inf)
        pred = np.full((len(sources), self.graph.n_states), -9999, np.int32)
        bucket = np.ceil(np.log2(np.maximum(need, 250.0) / 250.0)).astype(int)
        for b in np.unique(bucket).tolist():
            group = np.flatnonzero(bucket == b)
            limit = float(need[group].max())
            dist[group], pred[group] = dijkstra(self.line_graph, directed=True,
                                                indices=sources[group], limit=limit,
                                                return_predecessors=True)
        return dist, pred

    def _viterbi(self, cands: list, dt: np.ndarray, xy: np.ndarray, dist: np.ndarray,
                 row_of: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        cfg = self.cfg
        n = len(cands)
        score = -0.5 * (cands[0][2] / cfg.sigma_m) ** 2 + self._stand_prior(cands[0], True)
        back: list[np.ndarray] = [np.zeros(0, np.int64)]
        piece = np.zeros(n, np.int64)
        end_best: dict[int, int] = {}  # last report of a piece -> its best final candidate
        for i in range(1, n):
            (sa, pa, _, _), (sb, pb, db, _) = cands[i - 1], cands[i]
            route = self._route_m(sa, pa, sb, pb, dist, row_of)
            straight = float(np.hypot(*(xy[i] - xy[i - 1])))
            trans = -np.abs(route - straight) / cfg.beta_m
            trans[route > self._reach_m(dt[i])] = -np.inf
            total = score[:, None] + trans
            best = np.argmax(total, axis=0)
            top = total[best, np.arange(len(sb))]
            emis = -0.5 * (db / cfg.sigma_m) ** 2
            if not np.isfinite(top).any():  # a break: restart from the emission alone
                piece[i:] += 1
                end_best[i - 1] = int(np.argmax(score))
                back.append(np.full(len(sb), -1, np.int64))
                score = emis
                continue
            back.append(best)
            score = top + emis
        choice = np.zeros(n, np.int64)
        final = score + self._stand_prior(cands[-1], False)
        choice[-1] = int(np.argmax(final))
        for i in range(n - 1, 0, -1):
            prev = back[i][choice[i]]
            choice[i - 1] = prev if prev >= 0 else end_best[i - 1]  # < 0: a piece starts
        return choice, piece, float(final[choice[-1]])

    def _fast(self, xy: np.ndarray, t_first: np.ndarray, t_last: np.ndarray,
              group: np.ndarray, flight: Flight, reps: np.ndarray) -> np.ndarray:
        """Reports of the runway roll: faster than ``roll_speed_kt`` (the reported ground
        speed, else from positions), or in the roll's speed signature
        (:func:`~pipeline.match.roll.roll_signature`: a landing roll-out still slowing
        down, a take-off roll already speeding up)."""
        signature = roll_signature(flight.t, flight.groundspeed_kt, self.cfg.roll_speed_kt)
        rolling = np.bincount(group, signature.roll, int(group[-1]) + 1)[reps] > 0
        gs = np.full(int(group[-1]) + 1, np.nan)
        known = np.isfinite(flight.groundspeed_kt)
        if known.any():
            total = np.bincount(group[known], flight.groundspeed_kt[known], len(gs))
            count = np.bincount(group[known], minlength=len(gs))
            gs = np.where(count > 0, total / np.maximum(count, 1), np.nan)
        gs = gs[reps]
        step = np.hypot(*np.diff(xy, axis=0).T) / np.maximum(t_first[1:] - t_last[:-1], 1e-9)
        derived = np.minimum(np.r_[step, np.inf], np.r_[np.inf, step]) / KNOT_M_S
        derived[~np.isfinite(derived)] = 0.0
        return (np.where(np.isfinite(gs), gs, derived) > self.cfg.roll_speed_kt) | rolling

    def _runway_prior(self, cand: tuple, fast: bool) -> tuple:
        """A fast report lies on a runway: its other candidates lose ``runway_prior``."""
        if not fast or self.cfg.runway_prior == 0:
            return cand
        states, pos, dist, xy = cand
        extra = np.where(self.runway[states // 2], 0.0, self.cfg.runway_prior)
        # carried in the distance: -0.5 (d' / sigma)^2 = -0.5 (d / sigma)^2 - extra
        return states, pos, np.sqrt(dist ** 2 + 2.0 * extra * self.cfg.sigma_m ** 2), xy

    def _stand_prior(self, cand: tuple, start: bool) -> np.ndarray:
        """Log-prior of the first (last) report: leaving (reaching) a stand at its node."""
        g, (states, pos, _, _) = self.graph, cand
        if start:
            at = g.off_stand[states] & (pos <= self.cfg.radius_m)
        else:
            at = g.onto_stand[states] & (pos >= g.length_m[states] - self.cfg.radius_m)
        return np.where(at, self.cfg.stand_prior, 0.0)

    def _route_m(self, sa: np.ndarray, pa: np.ndarray, sb: np.ndarray, pb: np.ndarray,
                 dist: np.ndarray, row_of: np.ndarray) -> np.ndarray:
        g = self.graph
        via = dist[row_of[sa]][:, sb]  # from the end of a, through b to its end
        route = (g.length_m[sa] - pa)[:, None] + via - g.length_m[sb][None, :] + pb[None, :]
        same = sa[:, None] == sb[None, :]
        ahead = pb[None, :] - pa[:, None]
        along = np.where(ahead >= -self.cfg.backward_m, np.maximum(ahead, 0.0), -ahead)
        return np.where(same, along, route)  # a state's own distance is no loop

    def _path(self, state: np.ndarray, piece: np.ndarray, pred: np.ndarray,
              row_of: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        path, path_piece, index = [int(state[0])], [int(piece[0])], [0]
        for i in range(1, len(state)):
            a, b = int(state[i - 1]), int(state[i])
            if piece[i] != piece[i - 1]:
                path.append(b)
                path_piece.append(int(piece[i]))
            elif a != b:
                between = _walk(pred[row_of[a]], a, b)
                path.extend([*between, b])
                path_piece.extend([int(piece[i])] * (len(between) + 1))
            index.append(len(path) - 1)
        return (np.asarray(path, np.int64), np.asarray(path_piece, np.int64),
                np.asarray(index, np.int64))


def _thin(xy: np.ndarray, count: np.ndarray, spacing_m: float) -> np.ndarray:
    """Indices the HMM sees: a report closer than ``spacing_m`` to the last one kept is
    skipped (Newson & Krumm: its move is all noise), unless it is a stationary group
    (3 reports or more) or the last report.

    >>> _thin(np.array([[0, 0], [5, 0], [30, 0], [31, 0]]), np.ones(4, int), 20.0).tolist()
    [0, 2, 3]
    """
    keep, last = [0], xy[0]
    for i in range(1, len(xy)):
        if (np.hypot(*(xy[i] - last)) >= spacing_m or count[i] >= 3 or count[keep[-1]] >= 3
                or i == len(xy) - 1):
            keep.append(i)
            last = xy[i]
    return np.asarray(keep, np.int64)


def still_groups(xy: np.ndarray, groundspeed_kt: np.ndarray, radius_m: float,
                 still_kt: float = STILL_KT) -> np.ndarray:
    """Group id of each report: consecutive reports of one stationary period share one.

    A report joins the current group while it lies within ``radius_m`` of the group's
    mean position and within twice that of its first report (a slow mover drifts away
    from both) and its ground speed (where reported) is under ``still_kt``; a group
    begins only at such a still report (the last moving report before a stop stays
    alone: at a 5 kt stand link it is only metres from the stop); a single
    report out of reach, followed by one within it, stays in the group (an outlier)
    without moving its mean.

    >>> still_groups(np.array([[0, 0], [1, 0], [0, 1], [50, 0], [100, 0]]),
    ...              np.full(5, np.nan), 10.0).tolist()
    [0, 0, 0, 1, 2]

    The last report of a slow approach (5 kt: 4 m before the stop) stays on its own:

    >>> still_groups(np.array([[-8, 0], [-4, 0], [0, 0], [0, 1], [1, 0]]),
    ...              np.array([5.0, 5.0, 0.0, 0.0, 0.0]), 30.0).tolist()
    [0, 1, 2, 2, 2]
    """
    group = np.zeros(len(xy), np.int64)
    total, count = xy[0].astype(float).copy(), 1
    still = ~(groundspeed_kt >= still_kt)  # NaN (not reported) counts as still
    anchor, begun = xy[0], 0  # the current group's first report
    for i in range(1, len(xy)):
        near = (np.hypot(*(xy[i] - total / count)) <= radius_m
                and np.hypot(*(xy[i] - anchor)) <= 2.0 * radius_m)
        if still[i] and still[begun] and near:
            total += xy[i]
            count += 1
            group[i] = group[i - 1]
        elif (count > 1 and i + 1 < len(xy) and still[i + 1]
              and np.hypot(*(xy[i + 1] - total / count)) <= radius_m
              and np.hypot(*(xy[i + 1] - anchor)) <= 2.0 * radius_m):
            group[i] = group[i - 1]  # one outlying report inside a stationary period
        else:
            group[i] = group[i - 1] + 1
            total, count, anchor, begun = xy[i].astype(float).copy(), 1, xy[i], i
    moving = ~still | np.isnan(groundspeed_kt)  # reported still: never trimmed off
    return _merge(_trim(group, xy, 2.0 * radius_m / 3.0, moving), xy, 2.0 * radius_m / 3.0)


def _merge(group: np.ndarray, xy: np.ndarray, radius_m: float) -> np.ndarray:
    """Join stationary groups (3 reports or more) whose means lie within ``radius_m``,
    with the at most 2 reports between them: one stationary period split by outliers."""
    n = int(group[-1]) + 1
    count = np.bincount(group, minlength=n)
    mean = np.column_stack([np.bincount(group, xy[:, k], n) for k in (0, 1)]) / count[:, None]
    target = np.arange(n)
    last = -1  # the last stationary group kept
    for g in range(n):
        if count[g] < 3:
            continue
        between = count[last + 1:g].sum() if last >= 0 else 99
        if last >= 0 and between <= 2 and np.hypot(*(mean[g] - mean[target[last]])) <= radius_m:
            target[last + 1:g + 1] = target[last]
        last = g
    _, dense = np.unique(target[group], return_inverse=True)
    return dense.astype(np.int64)


def _trim(group: np.ndarray, xy: np.ndarray, radius_m: float, may_move: np.ndarray
          ) -> np.ndarray:
    """Split off the leading and trailing members of a group far from its mean.

    An aircraft rolling into (out of) a parking spot joins the group before (after)
    it stops, as the mean follows the parked reports.
    """
    out, label, start = np.empty_like(group), 0, 0
    for end in np.r_[np.flatnonzero(np.diff(group)) + 1, len(group)].tolist():
        members = np.arange(start, end)
        if len(members) < 3:  # nothing to trim
            out[members] = label + np.arange(len(members))
            label += len(members)
            start = end
            continue
        far = (np.hypot(*(xy[members] - xy[members].mean(axis=0)).T) > radius_m) \
            & may_move[members]
        lo, hi = 0, len(members)
        while hi - lo > 2 and far[lo]:
            lo += 1
        while hi - lo > 2 and far[hi - 1]:
            hi -= 1
        core = np.r_[np.arange(lo), np.full(hi - lo, lo), np.arange(hi, len(members))]
        _, dense = np.unique(core, return_inverse=True)  # leading/trailing: one each
        out[members] = label + dense
        label += int(dense.max()) + 1
        start = end
    return out


def _walk(pred_row: np.ndarray, a: int, b: int) -> list[int]:
    """States strictly between ``a`` and ``b`` on the shortest allowed connection."""
    between = []
    node = int(pred_row[b])
    while node != a and node >= 0:
        between.append(node)
        node = int(pred_row[node])
    return between[::-1]


def _empty() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    return (np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros((0, 2)))


def _nothing(n_points: int) -> Matched:
    z = np.zeros(0, np.int64)
    return Matched(z, z, np.zeros(0), np.zeros(0), np.zeros((0, 2)), z, z, z, z, n_points,
                   n_points, 0)
