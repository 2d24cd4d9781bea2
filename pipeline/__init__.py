"""airground library: OSM airport data to taxi-routing graphs, routes and RL agents.

No printing, typer or rich here: the CLI in ``cli/`` renders what this package
returns and raises.
"""

__version__ = "0.1.0"
