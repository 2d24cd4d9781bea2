"""The one episode record: where each aircraft is, where it goes, its budget and its clock.

:class:`Episodes` holds, for a batch of aircraft of any shape (``[B]`` for
:class:`~pipeline.rl.env.TaxiEnv` and the policy rollout, ``[E, N]`` for
:class:`~pipeline.traffic.multi_env.MultiTaxiEnv`), the current state, the
destination row, the optimal node count, the step limit, the steps taken, the
reward, the invalid actions, the cost of the moves made and a clock in seconds.

The clock is driven by the one speed rule: a move into slot ``i`` advances it by
``tables.slot_drive_s[state, i]`` (the segment's length over
:func:`pipeline.cost_model.drive_speed_kt`, see
:func:`pipeline.rl.slots.slot_drive_s`), the same seconds the router's
``taxi_time_s`` and the trajectories count. It is the place where "wait N
seconds at this node" goes (:meth:`Episodes.wait`); the single-aircraft task
never waits, so its results do not depend on the clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from pipeline.rl.scenarios import TaxiTables


def step_limit(sp_nodes: torch.Tensor, alpha: float) -> torch.Tensor:
    """``ceil(alpha * SP_nodes)``: the episode's step budget.

    >>> step_limit(torch.tensor([4, 10]), 1.5).tolist()
    [6, 15]
    """
    return torch.ceil(alpha * sp_nodes.to(torch.float64) - 1e-9).to(torch.int64)


@dataclass
class Episodes:
    """Per-aircraft episode state, one tensor per field, all of one batch shape."""

    state: torch.Tensor      # int64: global state index (where the aircraft stands)
    dest: torch.Tensor       # int64: destination row of the tables
    dest_node: torch.Tensor  # int64: global node index of the destination
    sp_nodes: torch.Tensor   # int64: node count of the optimal route
    limit: torch.Tensor      # int64: step budget, ceil(alpha * sp_nodes)
    steps: torch.Tensor      # int64: decisions taken
    reward: torch.Tensor     # float32: reward so far
    invalid: torch.Tensor    # int64: invalid actions (the aircraft stayed)
    cost_s: torch.Tensor     # float64: cost of the moves made (cost model, seconds)
    clock_s: torch.Tensor    # float64: seconds since the start (driving + waiting)

    @classmethod
    def empty(cls, shape: tuple[int, ...]) -> Episodes:
        """A batch of the given shape with nothing started."""
        def z(dtype: torch.dtype) -> torch.Tensor:
            return torch.zeros(shape, dtype=dtype)
        return cls(z(torch.int64), z(torch.int64), z(torch.int64), torch.ones(shape,
                   dtype=torch.int64), torch.ones(shape, dtype=torch.int64), z(torch.int64),
                   z(torch.float32), z(torch.int64), z(torch.float64), z(torch.float64))

    def start(self, which: torch.Tensor | slice, tables: TaxiTables, states: torch.Tensor,
              dests: torch.Tensor, alpha: float, sp_nodes: torch.Tensor | None = None) -> None:
        """(Re)start the episodes selected by ``which`` (a mask or index over the batch).

        ``sp_nodes`` defaults to the tables' optimal node counts.
        """
        sp = tables.sp_nodes(dests, states) if sp_nodes is None else sp_nodes
        self.state[which] = states
        self.dest[which] = dests
        self.dest_node[which] = tables.dest_node[dests]
        self.sp_nodes[which] = sp
        self.limit[which] = step_limit(sp, alpha)
        for field in (self.steps, self.reward, self.invalid, self.cost_s, self.clock_s):
            field[which] = 0

    def set_alpha(self, alpha: float) -> None:
        """A new difficulty coefficient: every running episode's budget is recomputed."""
        self.limit = step_limit(self.sp_nodes, alpha)

    def advance(self, rows: torch.Tensor, tables: TaxiTables, action: torch.Tensor,
                new_state: torch.Tensor, reward: torch.Tensor, valid: torch.Tensor) -> None:
        """Record one decision of the aircraft ``rows`` (an index tensor into the flat batch).

        A valid move advances the clock by the slot's drive time and adds the slot's
        cost; an invalid one leaves the aircraft (and its clock) where it was.
        """
        flat = self._flat()
        old = flat["state"][rows]
        zero = torch.zeros(len(rows), dtype=torch.float64)
        flat["cost_s"][rows] += torch.where(valid, tables.slot_cost64_t[old, action], zero)
        drive = tables.slot_drive_s
        if drive is None:
            raise ValueError("the tables have no slot drive times; build them with build_tables.")
        flat["clock_s"][rows] += torch.where(valid, drive[old, action], zero)
        flat["state"][rows] = new_state
        flat["steps"][rows] += 1
        flat["invalid"][rows] += (~valid).long()
        flat["reward"][rows] += reward

    def wait(self, rows: torch.Tensor, seconds: torch.Tensor | float) -> None:
        """Hold the aircraft ``rows`` where they are for ``seconds`` (the clock runs on)."""
        self._flat()["clock_s"][rows] += seconds

    def arrived(self, tables: TaxiTables) -> torch.Tensor:
        """Aircraft standing at their destination node."""
        return tables.head_node[self.state] == self.dest_node

    def out_of_steps(self) -> torch.Tensor:
        """Aircraft that used their step budget."""
        return self.steps >= self.limit

    def _flat(self) -> dict[str, torch.Tensor]:
        """Flat views of the fields (writes go through to the batch)."""
        return {name: getattr(self, name).view(-1) for name in
                ("state", "steps", "reward", "invalid", "cost_s", "clock_s")}
