"""Many aircraft at once (docs/design.md §8): trajectories, separation in metres, the
zone planners, runway operations, the multi-aircraft env and the simulate stage.

Modules, in the order the data flows:

- :mod:`~pipeline.traffic.experiment`: seeded traffic samples (operational:
  departures and arrivals on runways; or random pairs);
- :mod:`~pipeline.traffic.trajectory`: routes (lists of states) + start times
  -> time-stamped legs with the cost model's speeds;
- :mod:`~pipeline.traffic.zones`: the geometric conflict zones of a graph
  (pieces of the polylines within ``separation_m``), waiting rules;
- :mod:`~pipeline.traffic.separation`: the exact detector of losses of
  separation (encounters) in continuous time;
- :mod:`~pipeline.traffic.operations`: runway use (take-off rolls, landing
  windows) and runway incursions;
- :mod:`~pipeline.traffic.zone_search` and the planners
  :mod:`~pipeline.traffic.plan_fcfs`, :mod:`~pipeline.traffic.plan_sipp`,
  :mod:`~pipeline.traffic.plan_priority`, :mod:`~pipeline.traffic.plan_pbs`:
  zone-time reservations, zero encounters by construction;
- :mod:`~pipeline.traffic.zone_experiment`: the planners' table;
- :mod:`~pipeline.traffic.simulate`: the ``simulate`` stage;
- :mod:`~pipeline.traffic.figures`, :mod:`~pipeline.traffic.tracks`: the
  report's figures and position samples;
- :mod:`~pipeline.traffic.multi_env`: N aircraft sharing one policy as a
  TorchRL multi-agent env, and :mod:`~pipeline.traffic.multi_train`: the
  study's continued PPO training in it (``airground train-multi``).
"""
