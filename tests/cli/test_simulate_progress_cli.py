"""``airground simulate`` in a real process whose stderr is a pipe (a log file, CI): the
progress is plain lines, the stages in order and the planning every tenth of the aircraft
(issue 17, item 5)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_simulate_without_a_tty_prints_stage_and_planning_lines(tmp_path: Path) -> None:
    from tests.policies import grid_root
    root = grid_root(tmp_path)
    env = {k: v for k, v in os.environ.items()
           if k not in {"FORCE_COLOR", "TTY_COMPATIBLE", "TTY_INTERACTIVE"}}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    done = subprocess.run([sys.executable, "-c", "from cli.main import main; main()",
                           "--artifacts", str(root), "simulate", "--policy", "router",
                           "--aircraft", "40", "--set", "simulate.pairs=random"],
                          capture_output=True, text=True, env=env, timeout=300, check=False,
                          stdin=subprocess.DEVNULL)
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert not any("\x1b[" in line or "\r" in line for line in lines)  # no live bar
    stages = [m.group(1) for line in lines if (m := re.match(r"simulate \S+ .*step (\w+)", line))]
    assert stages == ["routes", "trajectories", "planning", "encounters", "writing", "done"]
    planned = [int(m.group(1)) for line in lines
               if (m := re.match(r"planning (\d+)/40\b", line))]
    # the first, then one per tenth of the aircraft (4 of 40), the last: 0, 4, ..., 40
    assert planned == list(range(0, 41, 4)), lines
    first_plan = next(k for k, line in enumerate(lines) if line.startswith("planning "))
    last_plan = max(k for k, line in enumerate(lines) if line.startswith("planning "))
    step = [k for k, line in enumerate(lines) if line.startswith("simulate ")]
    assert step[2] < first_plan and last_plan < step[3]  # inside the planning stage
    for method in ("shared", "fcfs"):  # the detector's join, in probes, from 0 to all
        done = [m.groups() for line in lines
                if (m := re.match(rf"encounters \({method}\) (\d+)/(\d+)", line))]
        assert done[0][0] == "0" and done[-1][0] == done[-1][1] != "0", lines
