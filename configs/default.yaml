# airground configuration: every section with its defaults.
# configs/default.yaml is generated from pipeline/config.py by `make configs`.

# fetch-osm: where OSM data comes from.
fetch_osm:
  endpoint: https://overpass-api.de/api/interpreter  # Overpass API URL.
  timeout_s: 180.0  # Per-request timeout (socket and server).
  retries: 4  # Retries on 429, 5xx and timeouts.
  backoff_s: 2.0  # First retry delay; doubles each retry.
  mirror: null  # Folder with <ICAO>.osm files read instead.

# build-graph: movement network, repairs and the junction graph.
build_graph:
  include_runways: true  # Keep aeroway=runway ways in the network.
  connect_crossings: false  # Connect runway/taxiway crossings that share no OSM node.
  keep_components: largest  # Which connected components to keep.
  duplicate_tolerance_m: 0.05  # Nodes closer than this are merged as duplicates.
  snap_max_m: 250.0  # Stands/gates farther than this from the network are dropped.

# annotate-segments: speed limits and the turning-segment rule.
annotate_segments:
  taxiway_speed_kt: 30.0  # Speed limit on taxiways.
  taxilane_speed_kt: 15.0  # Speed limit on taxilanes.
  runway_speed_kt: 30.0  # Taxi speed limit on runways.
  turning_curvature_deg: 30.0  # A segment curving more than this is a turning segment.

# Cost model of the optimal router (DESIGN §4).
route:
  max_turn_deg: 90.0  # Largest allowed heading change.
  turn_threshold_deg: 30.0  # Above this heading change or curvature: turn speed.
  straight_speed_kt: 30.0  # Speed on straight segments.
  turn_speed_kt: 10.0  # Speed on turning segments.
  turn_penalty_s_per_deg: 0.1  # Seconds of cost per degree of heading change.
