"""Real ground tracks on the graph: read, map-match, time, compare with the optimum.

The data flows one way through the modules:

- :mod:`~pipeline.match.tracks`: track files (traffic / OpenSky layout) -> flights;
- :mod:`~pipeline.match.hmm`: a flight -> its driven directed-segment path (HMM, Viterbi);
- :mod:`~pipeline.match.timeline`: the path in time -> roll, taxi window, stops, speeds;
- :mod:`~pipeline.match.compare`: against the router's optimum, per stand group and
  runway, and the speed calibration;
- :mod:`~pipeline.match.stage`: the ``match`` stage and its artifact;
- :mod:`~pipeline.match.figures`: the report's figures;
- :mod:`~pipeline.match.synthetic`: tracks with known routes (tests, benchmark).
"""
