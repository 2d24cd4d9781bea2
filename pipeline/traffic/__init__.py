"""Many aircraft at once (docs/design.md §8): time-stamped trajectories, conflicts, a
conflict-free reservation baseline, the multi-aircraft env and the simulate stage.

Modules, in the order the data flows:

- :mod:`~pipeline.traffic.trajectory`: routes (lists of states) + start times
  -> time-stamped legs with the cost model's speeds;
- :mod:`~pipeline.traffic.conflicts`: node, head-on and closing conflicts
  between those legs (interval overlaps found by sorting, vectorised);
- :mod:`~pipeline.traffic.reservation`: routes aircraft one after another
  through node and segment reservations (QPPTW-like), conflict-free by
  construction;
- :mod:`~pipeline.traffic.experiment`: seeded traffic samples and the
  conflicts / delay table;
- :mod:`~pipeline.traffic.simulate`: the ``simulate`` stage;
- :mod:`~pipeline.traffic.figures`: the report's multi-aircraft figures;
- :mod:`~pipeline.traffic.multi_env`: N aircraft sharing one policy as a
  TorchRL multi-agent env, and :mod:`~pipeline.traffic.multi_train`: the
  study's continued PPO training in it (``airground train-multi``).
"""
