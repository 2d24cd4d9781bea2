"""graph.png (Pillow): every style in its colour, north up, east right, the page's size.

The expectations are written from the inputs (where each line and node lies),
not from the renderer's own mapping: a blank or flipped picture fails.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.graph_figure import DROPPED_COLOUR, NODE_STYLE, SEGMENT_STYLE, render_graph
from tests.figures import assert_drawn, colour_pixels, read_rgb

LAT0, LON0 = 48.7, 2.35


def _lines_of(img: np.ndarray, colour: str, axis: int, least: int) -> np.ndarray:
    """Rows (axis 1) or columns (axis 0) holding at least ``least`` pixels of ``colour``.

    ``least`` is far above what text (tick labels, title) gives in one row or column.
    """
    rgb = np.array([int(colour[i:i + 2], 16) for i in (1, 3, 5)])
    hit = np.abs(img.astype(int) - rgb).max(axis=-1) <= 6
    return np.flatnonzero(hit.sum(axis=axis) >= least)


def _rows_with(img: np.ndarray, colour: str, least: int = 100) -> np.ndarray:
    return _lines_of(img, colour, 1, least)


def _cols_with(img: np.ndarray, colour: str, least: int = 100) -> np.ndarray:
    return _lines_of(img, colour, 0, least)


def test_every_style_is_drawn_where_its_data_lies(tmp_path: Path) -> None:
    # a runway along the north edge, a taxiway along the south edge, a taxilane on the
    # west side, stand links on the east side; dropped pieces in the middle
    north, south = LAT0 + 0.010, LAT0
    west, east = LON0, LON0 + 0.02
    lines = [np.array([[west, north], [east, north]]),
             np.array([[west, south], [east, south]]),
             np.array([[west, south], [west, north]]),
             np.array([[east, south], [east, north]])]
    aeroway = np.array(["runway", "taxiway", "taxilane", "stand_link"])
    nodes = pd.DataFrame({
        "lon": [west, east, west, east, LON0 + 0.01, LON0 + 0.005],
        "lat": [north, north, south, south, south, north],
        "kind": ["junction", "junction", "junction", "stand", "holding_position", "gate"]})
    dropped = pd.DataFrame({"a_lon": [LON0 + 0.008], "a_lat": [LAT0 + 0.005],
                            "b_lon": [LON0 + 0.012], "b_lat": [LAT0 + 0.005]})
    out = render_graph(tmp_path / "g.png", nodes, lines, aeroway, dropped, "TEST")
    img = read_rgb(out)
    # 12 in wide; as tall as the map's shape asks (8.5 in of map height per width, at 100 dpi)
    tall = 8.5 * 0.01 / (0.02 * np.cos(np.radians(LAT0 + 0.005))) / 0.89
    assert img.shape[:2] == (round(100 * tall), 1200)
    # each style far more than its legend swatch (about 30 pixels per row of a swatch)
    assert_drawn(out, {SEGMENT_STYLE["runway"][0]: 2000, SEGMENT_STYLE["taxiway"][0]: 900,
                       SEGMENT_STYLE["taxilane"][0]: 300, SEGMENT_STYLE["stand_link"][0]: 200,
                       DROPPED_COLOUR: 40, NODE_STYLE["holding_position"][1]: 10,
                       NODE_STYLE["gate"][1]: 10})
    inner = img[:, : int(0.78 * img.shape[1])]  # the legend lies right of the map
    runway_rows = _rows_with(inner, SEGMENT_STYLE["runway"][0])
    taxiway_rows = _rows_with(inner, SEGMENT_STYLE["taxiway"][0])
    assert runway_rows.max() < taxiway_rows.min()  # north is up
    taxilane_cols = _cols_with(inner, SEGMENT_STYLE["taxilane"][0])
    stand_cols = _cols_with(inner, SEGMENT_STYLE["stand_link"][0])
    assert taxilane_cols.max() < stand_cols.min()  # east is right
    # equal metres both ways: 0.02 deg of longitude against 0.01 deg of latitude at 48.7 N
    width_px = stand_cols.mean() - taxilane_cols.mean()
    height_px = taxiway_rows.mean() - runway_rows.mean()
    expected = 0.01 / (0.02 * np.cos(np.radians(LAT0 + 0.005)))
    assert abs(height_px / width_px - expected) < 0.03 * expected
    red = _rows_with(inner, DROPPED_COLOUR, least=20)
    assert runway_rows.max() < red.min() and red.max() < taxiway_rows.min()


def test_tall_airport_gets_a_taller_page(tmp_path: Path) -> None:
    lines = [np.array([[LON0, LAT0], [LON0 + 0.002, LAT0 + 0.03]])]
    nodes = pd.DataFrame({"lon": [LON0, LON0 + 0.002], "lat": [LAT0, LAT0 + 0.03],
                          "kind": ["junction", "junction"]})
    empty = pd.DataFrame({"a_lon": [], "a_lat": [], "b_lon": [], "b_lat": []})
    out = render_graph(tmp_path / "g.png", nodes, lines, np.array(["taxiway"]), empty, "TALL")
    img = read_rgb(out)
    assert img.shape == (1400, 1200, 3)  # clipped at 14 in
    assert colour_pixels(img, SEGMENT_STYLE["taxiway"][0]) > 1000
