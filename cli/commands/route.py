"""``airground route``: the optimal (or plain) taxi route between two endpoints, or a batch."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from cli.common import (
    ConfigOpt,
    JsonOpt,
    SetOpt,
    State,
    WideOpt,
    config_from,
    console,
    examples,
    frame_table,
    print_json,
    progress,
    show,
    state_of,
    summary_table,
)
from pipeline.errors import UsageError

if TYPE_CHECKING:
    import pandas as pd

    from pipeline.route import Router, RouteResult

ENDPOINT_HELP = ("OSM node id, stand/gate ref, holding-position ref or runway designator "
                 "(prefixes node:, stand:, gate:, hold:, runway: when ambiguous).")

SHOWN_STEPS = ("step", "segment", "ref", "name", "aeroway", "turn_deg", "speed_kt", "length_m",
               "seconds")
INSTRUCTION_COLUMNS = ("kind", "ref", "runway", "distance_m", "node")
# Kept first when the terminal is narrow (the others follow while they fit; --wide: all).
STEP_PRIORITY = ("step", "ref", "turn_deg", "speed_kt", "length_m", "seconds", "aeroway")


def route_command(
    ctx: typer.Context,
    origin: str | None = typer.Option(None, "--from", help=f"Departure: {ENDPOINT_HELP}"),
    destination: str | None = typer.Option(None, "--to", help=f"Destination: {ENDPOINT_HELP}"),
    graph: str = typer.Option("latest", "--graph", "-g",
                              help="Graph artifact: latest, an id (prefix) or a folder."),
    airport: str | None = typer.Option(None, "--airport", "-a",
                                       help="ICAO label: restrict 'latest' to this airport."),
    heading: float | None = typer.Option(None, "--heading", help="Departure heading (deg)."),
    plain: bool = typer.Option(False, "--plain",
                               help="Plain shortest path by length (turns ignored) instead."),
    geojson: Path | None = typer.Option(None, "--geojson", help="Write the route as GeoJSON."),
    html_out: Path | None = typer.Option(None, "--html",
                                         help="Write an interactive map of the route (one "
                                              "HTML file, works offline)."),
    pairs: Path | None = typer.Option(None, "--pairs",
                                      help="Batch: CSV with columns from,to."),
    out: Path | None = typer.Option(None, "--out", "-o",
                                    help="Batch output (.parquet or .csv); default "
                                         "<pairs>-routes.parquet."),
    config: Path | None = ConfigOpt,
    sets: list[str] | None = SetOpt,
    json_out: bool = JsonOpt,
    wide: bool = WideOpt,
    segments: bool = typer.Option(False, "--segments",
                                  help="List every segment driven instead of the instructions."),
    via: str | None = typer.Option(None, "--via",
                                   help="Taxiway refs to drive in this order (W2,W3): the "
                                        "optimal route that does."),
    avoid: str | None = typer.Option(None, "--avoid",
                                     help="Taxiway refs closed for this run (W5,W6); added to "
                                          "route.closed."),
) -> None:
    """Route between two endpoints (A*, docs/design.md §4), or every pair of a CSV (--pairs).

    The route is given as a controller would say it (taxi via, hold short, cross, line
    up; a runway designator as --to lines up on it, as --from starts at one of its exits);
    --segments lists every segment driven instead.
    """
    from pipeline.paths import check_writable
    from pipeline.route import check_output, load_router, read_pairs, route_geojson, route_pair

    state = state_of(ctx)
    cfg = config_from(config, sets).route
    via_refs = ref_list(via, "--via")
    if avoid is not None:
        cfg = cfg.model_copy(update={"closed": [*cfg.closed, *ref_list(avoid, "--avoid")]})
    if via_refs and pairs is not None:
        raise UsageError("--via constrains one route; pass --from and --to, not --pairs.")
    if pairs is None and (origin is None or destination is None):
        raise UsageError("pass --from and --to (or --pairs FILE for a batch).")
    if pairs is not None and (origin is not None or destination is not None):
        raise UsageError("pass either --from/--to or --pairs, not both.")
    if heading is not None and not 0 <= heading <= 360:  # also refuses nan
        raise UsageError(f"--heading {heading:g} is not a compass heading; pass degrees from "
                         "0 to 360 (0 = north, 90 = east).")
    if geojson is not None:
        check_writable(geojson, "--geojson", fix="pass --geojson FILE in a writable folder")
    if pairs is not None and html_out is not None:
        raise UsageError("--html draws one route; pass --from and --to, not --pairs.")
    if pairs is not None:  # check the output name and read the pairs before any routing
        target = check_output(out or pairs.with_name(f"{pairs.stem}-routes.parquet"))
        frame = read_pairs(pairs)
        router = load_router(state.store, graph, cfg, airport=airport)
        _batch(state, router, frame, target, plain, json_out)
        return
    router = load_router(state.store, graph, cfg, airport=airport)
    result = route_pair(router, str(origin), str(destination), heading_deg=heading,
                        plain=plain, via=via_refs)
    if geojson is not None:
        geojson.parent.mkdir(parents=True, exist_ok=True)
        geojson.write_text(json.dumps(route_geojson(router, result)), encoding="utf-8")
    if html_out is not None:
        _write_html(html_out, router, result, plain)
    if json_out:
        print_json({"artifact": str(router.artifact.path), **result.to_dict()})
        return
    _show(router, result, cfg.max_turn_deg, plain=plain, segments=segments, wide=wide,
          written={"geojson": geojson, "map": html_out})


def ref_list(value: str | None, option: str) -> list[str]:
    """Comma-separated refs of ``--via`` / ``--avoid`` (``None``: none).

    Raises
    ------
    UsageError
        The value names no ref (empty, or only commas).
    """
    if value is None:
        return []
    refs = [r.strip() for r in value.split(",") if r.strip()]
    if not refs:
        raise UsageError(f"{option} {value!r} names no taxiway; pass refs separated by commas "
                         f"({option} W2,W3).")
    return refs


def _show(router: Router, result: RouteResult, max_turn_deg: float, *, plain: bool,
          segments: bool, wide: bool, written: dict[str, Path | None]) -> None:
    """The route's table (instructions, or every segment with --segments) and its totals."""
    import pandas as pd

    from pipeline.route import route_steps

    kind = "plain shortest path" if plain else "optimal route"
    title = (f"{kind} {result.origin.label} -> {result.destination.label} "
             f"({router.artifact.label} {router.artifact.id})")
    if segments:
        steps = route_steps(router, result.route)
        show(frame_table(title, steps[list(SHOWN_STEPS)], max_rows=1000, wide=wide,
                         priority=STEP_PRIORITY))
    else:
        said = pd.DataFrame(result.said.steps, columns=list(INSTRUCTION_COLUMNS))
        show(frame_table(title, said, max_rows=1000, wide=wide, priority=INSTRUCTION_COLUMNS))
        console.print(result.said.text, highlight=False, soft_wrap=True)
    r = result.route
    totals: dict[str, object] = {
        "cost (s)": r.cost_s, "taxi time (s)": r.taxi_time_s, "length (m)": r.length_m,
        "nodes": r.n_nodes, "largest turn (deg)": r.max_turn_deg}
    if plain:
        totals[f"turns over {max_turn_deg:g} deg"] = result.sharp_turns
        totals["one-way segments driven backwards"] = result.wrong_way
    totals.update({name: str(path) for name, path in written.items() if path is not None})
    console.print(summary_table("totals", totals))


def _write_html(path: Path, router: Router, result: RouteResult, plain: bool) -> None:
    from pipeline.report import webmap
    from pipeline.route import route_steps

    kind = "plain shortest path" if plain else "optimal route"
    title = f"{kind} {result.origin.label} -> {result.destination.label}"
    r = result.route
    data = webmap.route_map_data(
        router.net.nodes, router.net.segments, r.segment_ids, result.origin.node_id,
        result.destination.node_id, f"{title}: {r.cost_s:.0f} s, {r.length_m:.0f} m",
        "#7f7f7f" if plain else "#2ca02c", (result.origin.label, result.destination.label))
    steps = route_steps(router, r)[list(SHOWN_STEPS)]
    table = steps.to_html(index=False, border=0, float_format=lambda v: f"{v:.1f}", na_rep="")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(webmap.route_page(f"{title} ({router.artifact.label})", data, table),
                    encoding="utf-8")


def _batch(state: State, router: Router, frame: pd.DataFrame, target: Path, plain: bool,
           json_out: bool) -> None:
    from pipeline.route import batch_summary, route_pairs, write_routes

    with progress(state, enabled=not json_out) as callback:
        routes = route_pairs(router, frame, plain=plain, progress=callback)
    meta = {**router.meta, "plain": plain}
    write_routes(routes, target, meta)
    summary = batch_summary(routes)
    if json_out:
        print_json({"artifact": str(router.artifact.path), "output": str(target),
                    **summary})
        return
    console.print(summary_table(f"route batch -> {target}", summary))


def register(app: typer.Typer) -> None:
    app.command("route", epilog=examples(
        "airground route --from stand:K30 --to runway:06",
        "airground route --from K30 --to 06 --html route.html --geojson route.geojson",
        "airground route --pairs pairs.csv --out routes.parquet",
        "airground route --from K30 --to 06 --via W2,W3 --avoid W1",
    ))(route_command)
