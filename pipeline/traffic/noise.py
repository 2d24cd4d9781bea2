"""Execution noise: late pushbacks and speed deviations, paired across methods (docs/noise.md).

A plan is made without knowing the noise; the noise is what happens when it
is flown (``simulate.noise``, :class:`~pipeline.config.NoiseConfig`):

- a *start delay*: the aircraft is ready to leave its origin this many seconds
  after it planned to (exponential, mean ``start_delay_mean_s``; 0: none);
- a *speed factor* per graph segment: on every segment it drives, the cost
  model's speed is multiplied by ``U(1 - d, 1 + d)``, ``d = speed_deviation``.

Paired comparisons: the noise of aircraft ``k`` of sample ``s`` is drawn from
its own generator, seeded by ``(noise seed, s, k)``, and holds one factor per
*segment* of the graph (a leg's factor is its segment's), so it is the same
whatever method flies that aircraft and whatever route it takes, and does not
depend on the other aircraft. The uniforms under the draws do not depend on
``start_delay_mean_s`` or ``speed_deviation`` either (common random numbers:
a larger deviation scales the same deviations).

Open loop (:func:`execute_open_loop`): the plan as planned, blind to the noise:
the same routes, the same wait at the same legs (the gate delay included),
the start delay added to the gate delay, every leg at its speed times its
factor. The reactive layer (:mod:`pipeline.traffic.reactive`) flies the same
noise with feedback.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.config import NoiseConfig, SimulateConfig
from pipeline.cost_model import StateGraph
from pipeline.traffic.trajectory import Trajectories, build_trajectories, turn_delay_s


@dataclass(frozen=True)
class AircraftNoise:
    """The noise of some aircraft: start delay and one speed factor per graph segment.

    Attributes
    ----------
    start_delay_s : float64 [A]
    segment_factor : float64 [A, S]
        Speed multiplier of aircraft ``i`` on segment ``k`` (either direction).
    """

    start_delay_s: np.ndarray
    segment_factor: np.ndarray

    def leg_factors(self, routes: Sequence[Sequence[int] | np.ndarray]) -> list[np.ndarray]:
        """Per aircraft, the factor of each leg of its route (states; segment = state // 2)."""
        return [self.segment_factor[i, np.asarray(r, np.int64) // 2]
                for i, r in enumerate(routes)]


def draw_noise(cfg: NoiseConfig, n_segments: int, samples: Sequence[int] | np.ndarray,
               aircraft: Sequence[int] | np.ndarray) -> AircraftNoise:
    """The noise of aircraft ``aircraft[i]`` of sample ``samples[i]`` (see module doc).

    Each aircraft's generator is ``default_rng([seed, sample, aircraft])``: its first
    uniform gives the start delay (inverse exponential), the next ``n_segments`` the
    segment factors.

    >>> a = draw_noise(NoiseConfig(speed_deviation=0.2, seed=1), 4, [0, 0], [0, 1])
    >>> b = draw_noise(NoiseConfig(speed_deviation=0.2, seed=1), 4, [0], [1])
    >>> bool((a.segment_factor[1] == b.segment_factor[0]).all())
    True
    """
    samples = np.asarray(samples, np.int64).ravel()
    aircraft = np.asarray(aircraft, np.int64).ravel()
    u = np.empty((len(samples), 1 + n_segments))
    for i, (s, k) in enumerate(zip(samples.tolist(), aircraft.tolist(), strict=True)):
        u[i] = np.random.default_rng([cfg.seed, s, k]).random(1 + n_segments)
    start = -cfg.start_delay_mean_s * np.log1p(-u[:, 0])
    factor = 1.0 + cfg.speed_deviation * (2.0 * u[:, 1:] - 1.0)
    return AircraftNoise(start, factor)


def sample_noise(cfg: NoiseConfig, n_segments: int, sample: int, n_aircraft: int
                 ) -> AircraftNoise:
    """The noise of aircraft ``0 .. n_aircraft - 1`` of one sample."""
    return draw_noise(cfg, n_segments, np.full(n_aircraft, sample), np.arange(n_aircraft))


def within_sample(sample: np.ndarray) -> np.ndarray:
    """Index of each aircraft among those of its sample, in order.

    >>> within_sample(np.array([0, 0, 1, 0, 1])).tolist()
    [0, 1, 0, 2, 1]
    """
    sample = np.asarray(sample, np.int64)
    order = np.argsort(sample, kind="stable")
    ranked = np.empty(len(sample), np.int64)
    _, first, counts = np.unique(sample[order], return_index=True, return_counts=True)
    ranked[order] = np.arange(len(sample)) - np.repeat(first, counts)
    return ranked


def trajectory_noise(cfg: NoiseConfig, graph: StateGraph, traj: Trajectories
                     ) -> tuple[np.ndarray, list[np.ndarray]]:
    """Start delays and per-leg speed factors of a :class:`Trajectories`' aircraft.

    Aircraft ``i`` is the :func:`within_sample`-th aircraft of its ``traj.sample``
    (for one planner's output: its index in the traffic sample).

    Returns
    -------
    (start_delay_s [A], leg factors: one array per aircraft, one factor per leg)
    """
    noise = draw_noise(cfg, graph.net.n_segments, traj.sample, within_sample(traj.sample))
    return noise.start_delay_s, noise.leg_factors(traj.routes())


def execute_open_loop(graph: StateGraph, plan_traj: Trajectories,
                      noise: NoiseConfig | None = None, sim: SimulateConfig | None = None
                      ) -> Trajectories:
    """Fly a plan as planned under noise (see module doc).

    Parameters
    ----------
    plan_traj
        The planned trajectories (any planner's, one or many samples).
    noise
        Noise to fly under (default ``sim.noise``).
    sim
        ``simulate`` section (``turn_delay_s``: the plan's turn delays are kept).

    Returns
    -------
    Trajectories
        Same aircraft, routes and order; waits as planned, the start delay added to
        the gate delay, every leg's speed times its segment's factor.
    """
    sim = sim or SimulateConfig()
    noise = noise or sim.noise
    start, factors = trajectory_noise(noise, graph, plan_traj)
    routes = plan_traj.routes()
    waits = []
    for i, (f, n) in enumerate(zip(plan_traj.first_leg, plan_traj.n_legs, strict=True)):
        legs = slice(f, f + n)
        w = plan_traj.wait_s[legs] - turn_delay_s(graph, plan_traj.theta_deg[legs], sim)
        w = np.maximum(w, 0.0)  # the plan's own waits (turn delays are added back)
        if n:
            w[0] += start[i]
        waits.append(w)
    return build_trajectories(graph, routes, plan_traj.scheduled_s, sim, waits=waits,
                              sample=plan_traj.sample, origins=plan_traj.origin,
                              speed_factors=factors)
