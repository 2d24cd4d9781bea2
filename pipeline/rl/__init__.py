"""The reinforcement-learning side of airground (docs/design.md §5-§6).

- :mod:`pipeline.rl.scenarios` builds the precomputed tables (:class:`TaxiTables`):
  candidate slots, cost-to-go and optimal hop counts, and the departure/destination pools.
- :mod:`pipeline.rl.env` holds the pure batched step functions and the TorchRL ``TaxiEnv``.
- :mod:`pipeline.rl.reference_env` is the plain single-aircraft env (tests, benchmark).
- :mod:`pipeline.rl.models`, :mod:`pipeline.rl.curriculum`, :mod:`pipeline.rl.train`,
  :mod:`pipeline.rl.policy` (artifact load and the batched greedy ``rollout``).
"""
