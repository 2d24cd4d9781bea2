"""Interactive maps (Leaflet) for the report and ``route --html``: one self-contained page.

Leaflet 1.9.4 (BSD-2-Clause, ``vendor/leaflet``, from the npm registry) and
``webmap.js`` are inlined into the page, its images as data URIs, and no tile
server is used: the page works offline and from a file. A map shows the
graph (taxiway refs and names on hover), stands and gates, holding
positions, routes, endpoints and, for a simulation, the aircraft on a time
slider (``tracks.parquet``). :func:`map_block` takes the data that the
``*_data`` helpers build.
"""

from __future__ import annotations

import base64
import html
import json
import re
from collections.abc import Iterable, Sequence
from importlib import resources
from typing import Any

import numpy as np
import pandas as pd

from pipeline.artifacts import Artifact
from pipeline.report.figures import AGENT, OPTIMAL, OSM_ATTRIBUTION

VENDOR = ("vendor", "leaflet")
COLOURS = {"runway": "#444444", "taxiway": "#d4a017", "taxilane": "#8c8cd9",
           "stand_link": "#9e9e9e", "other": "#bdbdbd"}
DIGITS = 6  # about 0.1 m
MAX_TRACK_POINTS = 40_000  # samples kept for the slider (every n-th beyond that)


def _vendor(*parts: str) -> Any:
    return resources.files("pipeline.report").joinpath(*VENDOR, *parts)


def assets() -> str:
    """Leaflet's CSS (images inlined), Leaflet's JS and the map code, for a page's head."""
    css = _vendor("leaflet.css").read_text(encoding="utf-8")

    def inline(match: re.Match[str]) -> str:
        data = base64.b64encode(_vendor("images", match.group(1)).read_bytes()).decode("ascii")
        return f"url(data:image/png;base64,{data})"

    css = re.sub(r"url\(images/(layers(?:-2x)?\.png)\)", inline, css)
    css = re.sub(r"url\(images/[^)]*\)", "none", css)  # marker icons: the maps use circles
    js = _vendor("leaflet.js").read_text(encoding="utf-8")
    js = js.replace("//# sourceMappingURL=leaflet.js.map", "")
    code = resources.files("pipeline.report").joinpath("webmap.js").read_text(encoding="utf-8")
    style = (".ag-map { height: 560px; border: 1px solid #ddd; background: #f7f7f2; }\n"
             ".ag-time { margin: 0.3rem 0 1rem; font-size: 0.85rem; }\n"
             ".ag-time input { width: 60%; vertical-align: middle; }")
    return (f"<style>\n{css}\n{style}\n</style>\n<script>\n{js}\n</script>\n"
            f"<script>\n{code}\n</script>")


def map_block(map_id: str, data: dict[str, Any], caption: str = "") -> str:
    """The map's element and the script that draws ``data`` into it (needs :func:`assets`)."""
    payload = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    note = f'<p class="note">{html.escape(caption)}</p>' if caption else ""
    return (f'<div id="{html.escape(map_id)}" class="ag-map"></div>{note}\n'
            f'<script>airgroundMap("{html.escape(map_id)}", {payload});</script>')


def empty_data() -> dict[str, Any]:
    """A map's data with nothing on it yet."""
    return {"attribution": OSM_ATTRIBUTION, "colours": COLOURS, "segments": [], "holds": [],
            "stands": [], "routes": [], "points": [], "aircraft": None}


def graph_data(nodes: pd.DataFrame, segments: pd.DataFrame) -> dict[str, Any]:
    """The graph of an annotate-segments artifact: segments, stands/gates, holding positions."""
    data = empty_data()
    for row in segments.sort_values("segment_id").to_dict("records"):
        data["segments"].append({"c": latlon(row["geometry"]), "a": str(row["aeroway"]),
                                 "t": segment_text(row)})
    for row in nodes.to_dict("records"):
        point = [round(float(row["lat"]), DIGITS), round(float(row["lon"]), DIGITS)]
        ref = _text(row.get("ref"))
        if row["kind"] == "holding_position":
            kind = _text(row.get("holding_type"))
            data["holds"].append({"p": point, "t": f"holding position {ref or row['node_id']}"
                                                   + (f" ({kind})" if kind else "")})
        elif row["kind"] in ("stand", "gate"):
            data["stands"].append({"p": point, "t": f"{row['kind']} {ref or row['node_id']}"})
    return data


def segment_text(row: dict[str, Any]) -> str:
    """Hover text of a segment: ref, name, aeroway and length.

    >>> segment_text({"ref": "W1", "name": None, "aeroway": "taxiway", "length_m": 123.4})
    'W1 · taxiway · 123 m'
    """
    ref, name = _text(row.get("ref")), _text(row.get("name"))
    head = " ".join(x for x in (ref, name) if x) or "(no ref)"
    return f"{head} · {row['aeroway']} · {float(row['length_m']):.0f} m"


def _text(value: Any) -> str:
    return "" if value is None or (isinstance(value, float) and np.isnan(value)) else str(value)


def latlon(points: Iterable[Sequence[float]]) -> list[list[float]]:
    """``[lon, lat]`` points as Leaflet's ``[lat, lon]``, rounded."""
    return [[round(float(p[1]), DIGITS), round(float(p[0]), DIGITS)] for p in points]


def segment_lines(segments: pd.DataFrame, segment_ids: Iterable[int]
                  ) -> list[list[list[float]]]:
    """The polylines of ``segment_ids`` (a route drawn as one multi-polyline)."""
    geometry = segments.set_index("segment_id")["geometry"]
    return [latlon(geometry.loc[int(k)]) for k in segment_ids]


def route_entry(name: str, lines: list[list[list[float]]], colour: str,
                dash: str | None = None, weight: int = 5) -> dict[str, Any]:
    """One route of a map: its segments' polylines, drawn as one path."""
    return {"name": name, "c": lines, "colour": colour, "dash": dash, "w": weight}


def point_entry(lat: float, lon: float, text: str, colour: str) -> dict[str, Any]:
    """One endpoint marker of a map."""
    return {"p": [round(float(lat), DIGITS), round(float(lon), DIGITS)], "t": text,
            "colour": colour}


def aircraft_data(tracks: pd.DataFrame, method: str = "shared") -> dict[str, Any] | None:
    """The slider's flights from ``tracks.parquet`` (one method), thinned to a size a page holds.

    ``initial`` is the first sample time with the most aircraft moving.
    """
    rows = tracks[tracks["method"] == method] if "method" in tracks else tracks
    if rows.empty:
        return None
    every = max(1, int(np.ceil(len(rows) / MAX_TRACK_POINTS)))
    flights = []
    for flight_id, one in rows.groupby("flight_id", sort=False):
        one = one.sort_values("t_s")
        keep = np.zeros(len(one), bool)
        keep[::every] = True
        keep[-1] = True
        one = one[keep]
        flights.append({"id": str(one["callsign"].iloc[0]), "flight_id": str(flight_id),
                        "t": [round(float(t), 2) for t in one["t_s"]],
                        "lat": [round(float(v), DIGITS) for v in one["latitude"]],
                        "lon": [round(float(v), DIGITS) for v in one["longitude"]]})
    counts = rows.groupby("t_s")["flight_id"].nunique()
    start = rows["timestamp"].iloc[0] - pd.to_timedelta(rows["t_s"].iloc[0], unit="s")
    return {"start_ms": round(pd.Timestamp(start).timestamp() * 1000),
            "t0": float(np.floor(rows["t_s"].min())), "t1": float(np.ceil(rows["t_s"].max())),
            "initial": float(counts.idxmax()), "flights": flights}


def route_page(title: str, data: dict[str, Any], table_html: str = "") -> str:
    """A standalone page holding one map (``route --html``)."""
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f"<title>{html.escape(title)}</title>\n{assets()}\n<style>body {{ font-family: "
            "system-ui, sans-serif; margin: 1.5rem auto; max-width: 1100px; padding: 0 1rem; }"
            " table { border-collapse: collapse; font-size: 0.82rem; } th, td { border: 1px "
            "solid #ddd; padding: 0.15rem 0.4rem; text-align: right; }</style>\n</head>\n"
            f"<body>\n<h1>{html.escape(title)}</h1>\n{map_block('route-map', data)}\n"
            f"{table_html}\n<footer><p>Map data {html.escape(OSM_ATTRIBUTION)}.</p></footer>\n"
            "</body>\n</html>\n")



def route_map_data(nodes: pd.DataFrame, segments: pd.DataFrame, segment_ids: Iterable[int],
                   origin_id: int, destination_id: int, name: str, colour: str,
                   endpoints: tuple[str, str] = ("departure", "destination")) -> dict[str, Any]:
    """The graph with one route and its two endpoints (``route --html``)."""
    data = graph_data(nodes, segments)
    data["routes"].append(route_entry(name, segment_lines(segments, segment_ids), colour))
    where = nodes.set_index("node_id")
    for node_id, text, fill in ((origin_id, endpoints[0], "#ff8c00"),
                                (destination_id, endpoints[1], "#2ca02c")):
        data["points"].append(point_entry(where.at[node_id, "lat"], where.at[node_id, "lon"],
                                          f"{text} {node_id}", fill))
    return data


PALETTE = ("#1f77b4", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22",
           "#7f7f7f", "#2ca02c", "#d62728")


def validation_maps(graphs: dict[str, Artifact], picks: pd.DataFrame) -> list[str]:
    """One map per airport of the report's route-map scenarios: optimal and agent routes."""
    blocks = []
    for airport, rows in picks.groupby("airport", sort=False):
        art = graphs[str(airport)]
        nodes, segments = art.read_table("nodes.parquet"), art.read_table("segments.parquet")
        data = graph_data(nodes, segments)
        where = nodes.set_index("node_id")
        for row in rows.to_dict("records"):
            scenario = int(row["scenario"])
            data["routes"].append(route_entry(
                f"scenario {scenario} optimal: {row['n_optimal']} nodes, "
                f"{row['cost_optimal_s']:.0f} s", segment_lines(segments,
                                                                row["optimal_segment_ids"]),
                OPTIMAL, weight=9))  # under the agent's: both show where they agree
            data["routes"].append(route_entry(
                f"scenario {scenario} agent: {row['n_agent']} nodes, delta "
                f"{row['delta']:.1f} %", segment_lines(segments, row["agent_segment_ids"]),
                AGENT, "8 6", weight=3))
            for node_id, text, fill in ((row["departure_id"], "departure", "#ff8c00"),
                                        (row["destination_id"], "destination", OPTIMAL)):
                data["points"].append(point_entry(
                    where.at[int(node_id), "lat"], where.at[int(node_id), "lon"],
                    f"scenario {scenario} {text} {int(node_id)}", fill))
        blocks.append(map_block(f"map-{airport}", data, (
            f"{airport}: the scenarios drawn below on an interactive map (wide green: optimal, "
            "red dashed: agent; hover a segment for its taxiway ref; layers at the top right).")))
    return blocks


def simulation_map(graph: Artifact, simulation: Artifact) -> str:
    """The simulation's routes and, from ``tracks.parquet``, its aircraft on a time slider."""
    nodes, segments = graph.read_table("nodes.parquet"), graph.read_table("segments.parquet")
    data = graph_data(nodes, segments)
    aircraft = simulation.read_table("aircraft.parquet")
    names = (aircraft.set_index("aircraft")["callsign"].astype(str).to_dict()
             if "callsign" in aircraft else {})
    routes = simulation.read_json("routes.geojson")["features"]
    for feature in routes:
        props = feature["properties"]
        if props.get("method") != "shared" or len(feature["geometry"]["coordinates"]) < 2:
            continue
        a = int(props["aircraft"])
        data["routes"].append(route_entry(f"{names.get(a, f'aircraft {a}')} route",
                                          [latlon(feature["geometry"]["coordinates"])],
                                          PALETTE[a % len(PALETTE)]))
    caption = "Routes of the shared policy"
    if "tracks.parquet" in simulation.manifest["outputs"]:
        data["aircraft"] = aircraft_data(simulation.read_table("tracks.parquet"))
        caption += "; the slider (or play) moves the aircraft along their tracks"
    return map_block("map-simulation", data, caption + ".")
