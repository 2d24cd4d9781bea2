"""A PNG picture of the graph, drawn with Pillow (no matplotlib: the stage starts faster).

The picture is a map in longitude/latitude with the latitude stretched by
``1 / cos(lat0)`` (equal metres along both axes), a frame with ticks, the
title, a legend right of the map and the OpenStreetMap attribution. Pillow
draws each polyline with one call (no anti-aliasing: each style keeps its
exact colour, which the figure tests count).
"""

from __future__ import annotations

import functools
import math
import struct
import zlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    import pandas as pd
    import pyarrow as pa

# Drawing order and style of each segment type: (colour, line width in points, label).
SEGMENT_STYLE = {
    "runway": ("#555555", 3.0, "runway"),
    "taxiway": ("#1f6fd1", 1.0, "taxiway"),
    "taxilane": ("#7fb3f0", 0.8, "taxilane"),
    "parking_position": ("#2ca02c", 0.6, "stand line"),
    "stand_link": ("#2ca02c", 0.5, "stand link"),
}
NODE_STYLE = {  # kind: (marker, colour, size (points squared), label)
    "junction": (".", "#000000", 2, "junction"),
    "holding_position": ("^", "#ff7f0e", 12, "holding position"),
    "stand": ("s", "#2ca02c", 6, "stand"),
    "gate": ("D", "#9467bd", 6, "gate"),
}
DROPPED_COLOUR = "#d62728"
DPI = 100
_PT = DPI / 72  # pixels per point
_INK = "#000000"
_MARGIN = 0.05  # share of the data range left free on each side


def render_graph(path: str | Path, nodes: pd.DataFrame | pa.Table, lines: list[NDArray],
                 aeroway: NDArray, dropped: pd.DataFrame | pa.Table, title: str) -> Path:
    """Draw segments by type, junctions, stands, gates, holding positions, dropped pieces.

    Parameters
    ----------
    path
        PNG file to write.
    nodes
        Graph nodes (``lon``, ``lat``, ``kind``): a pandas frame or an Arrow table.
    lines
        One ``(k, 2)`` array of ``[lon, lat]`` per segment.
    aeroway
        Segment type of each line.
    dropped
        Edges of dropped components (``a_lon, a_lat, b_lon, b_lat``).
    title
        Figure title.
    """
    offsets = np.cumsum([0, *(len(line) for line in lines)])
    points = np.concatenate(lines) if lines else np.zeros((0, 2))
    return render_polylines(path, nodes, points, offsets, aeroway, dropped, title)


def render_polylines(path: str | Path, nodes: pd.DataFrame | pa.Table, points: NDArray,
                     offsets: NDArray, aeroway: NDArray, dropped: pd.DataFrame | pa.Table,
                     title: str) -> Path:
    """:func:`render_graph` with the segments as flat ``(P, 2)`` points and ``S + 1`` offsets
    (segment ``i`` is ``points[offsets[i]:offsets[i + 1]]``)."""
    from PIL import Image, ImageDraw

    lon, lat = _numbers(nodes, "lon"), _numbers(nodes, "lat")
    lat0 = float(lat.mean())
    cos0 = math.cos(math.radians(lat0))
    wide = max(float(np.ptp(lon)) * cos0, 1e-6)
    height = float(np.clip(8.5 * float(np.ptp(lat)) / wide / 0.89, 5.0, 14.0))
    size = (12 * DPI, round(height * DPI))
    img = Image.new("RGB", size, "#ffffff")
    draw = ImageDraw.Draw(img)
    pieces = (np.column_stack([_numbers(dropped, c)
                               for c in ("a_lon", "a_lat", "b_lon", "b_lat")]).reshape(-1, 2)
              if len(dropped) else np.zeros((0, 2)))
    frame = _Frame(np.concatenate([points, np.c_[lon, lat], pieces]) if len(lon) else pieces,
                   size, 1.0 / cos0)
    aeroway = np.asarray(aeroway)
    # every polyline's pixels in one pass; colours resolved once per style (same pixels as
    # one ImageDraw call per polyline with the colour's name)
    bounds = np.asarray(offsets).tolist()
    flat = frame.pixels(points).ravel().tolist()
    legend: list[tuple[str, Any, str]] = []
    for kind, (colour, width, label) in SEGMENT_STYLE.items():
        chosen = np.flatnonzero(aeroway == kind).tolist()
        px = math.ceil(width * _PT)  # what anti-aliasing covers: 1 pt takes 2 pixels
        ink = _rgb(colour)
        for i in chosen:
            draw.line(flat[2 * bounds[i]:2 * bounds[i + 1]], fill=ink, width=px, joint="curve")
        if chosen:
            legend.append(("line", (colour, px), f"{label} ({len(chosen)})"))
    if len(dropped):
        ends = frame.pixels(pieces).reshape(-1, 4)
        for x0, y0, x1, y1 in ends.tolist():
            _dashed(draw, (x0, y0), (x1, y1), DROPPED_COLOUR, max(1, round(1.2 * _PT)))
        legend.append(("dash", (DROPPED_COLOUR, 2),
                       f"dropped components ({len(dropped)} edges)"))
    kinds = np.array(list(nodes["kind"].to_pylist() if hasattr(nodes, "schema")
                          else nodes["kind"]), dtype=object)
    for kind, (marker, colour, area, label) in NODE_STYLE.items():
        chosen = kinds == kind
        if chosen.any():
            radius = math.sqrt(area) * _PT / 2
            _markers(draw, marker, frame.pixels(np.c_[lon[chosen], lat[chosen]]).tolist(),
                     radius, _rgb(colour))
            legend.append(("marker", (marker, colour, 2 * radius),
                           f"{label} ({int(chosen.sum())})"))
    frame.draw_axes(img, draw, title)
    _legend(draw, frame, legend)
    font = _font(7)
    text = "© OpenStreetMap contributors"
    box = draw.textbbox((0, 0), text, font=font)
    draw.text((frame.right - 6 - (box[2] - box[0]), frame.bottom - 6 - (box[3] - box[1])),
              text, fill="#444444", font=font)
    _write_png(Path(path), img)
    return Path(path)


def _write_png(path: Path, img: Any) -> None:
    """An RGB image as PNG: one IDAT, rows unfiltered, zlib level 1.

    The pixels Pillow's own encoder would store, written in a third of its time (it
    tries every row filter; on a map that is mostly white they gain little).
    """
    width, height = img.size
    rows = np.frombuffer(img.tobytes(), np.uint8).reshape(height, 3 * width)
    raw = np.hstack([np.zeros((height, 1), np.uint8), rows]).tobytes()  # filter 0 per row

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)  # 8-bit RGB
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header)
                     + chunk(b"IDAT", zlib.compress(raw, 1)) + chunk(b"IEND", b""))


def _numbers(frame: pd.DataFrame | pa.Table, name: str) -> NDArray:
    """A float column of a pandas frame or an Arrow table (Arrow's to_numpy imports pandas)."""
    if hasattr(frame, "schema"):
        from pipeline.tables import to_numpy

        return to_numpy(frame.column(name)).astype(float)
    return np.asarray(frame[name], float)


class _Frame:
    """The map's box in pixels and the lon/lat -> pixel mapping (equal metres both ways)."""

    def __init__(self, points: NDArray, size: tuple[int, int], aspect: float):
        width, height = size
        left, right = 0.08 * width, 0.78 * width
        top, bottom = 0.06 * height, 0.93 * height
        lo = points.min(axis=0) if len(points) else np.zeros(2)
        hi = points.max(axis=0) if len(points) else np.ones(2)
        span = np.maximum(hi - lo, 1e-9)
        self.lo = lo - _MARGIN * span
        self.span = span * (1 + 2 * _MARGIN)
        scale = min((right - left) / self.span[0], (bottom - top) / (aspect * self.span[1]))
        self.scale = np.array([scale, -aspect * scale])
        box_w, box_h = scale * self.span[0], aspect * scale * self.span[1]
        self.left = (left + right - box_w) / 2
        self.top = (top + bottom - box_h) / 2
        self.right, self.bottom = self.left + box_w, self.top + box_h

    def pixels(self, lonlat: NDArray) -> NDArray:
        """``(k, 2)`` pixel positions of ``[lon, lat]`` rows."""
        return (np.asarray(lonlat, float) - self.lo) * self.scale + (self.left, self.bottom)

    def draw_axes(self, img: Any, draw: Any, title: str) -> None:
        """Frame, ticks with labels, axis labels and the title."""
        from PIL import Image, ImageDraw

        font, big = _font(10), _font(12)
        draw.rectangle((self.left, self.top, self.right, self.bottom), outline=_INK, width=1)
        for axis in (0, 1):
            lo, hi = float(self.lo[axis]), float(self.lo[axis] + self.span[axis])
            for value, text in _ticks(lo, hi):
                x, y = self.pixels(np.array([[value, value]]))[0]
                if axis == 0:
                    draw.line((x, self.bottom, x, self.bottom + 5), fill=_INK)
                    w = draw.textlength(text, font=font)
                    draw.text((x - w / 2, self.bottom + 8), text, fill=_INK, font=font)
                else:
                    draw.line((self.left - 5, y, self.left, y), fill=_INK)
                    w = draw.textlength(text, font=font)
                    draw.text((self.left - 8 - w, y - 7), text, fill=_INK, font=font)
        w = draw.textlength("longitude", font=font)
        draw.text(((self.left + self.right - w) / 2, self.bottom + 26), "longitude", fill=_INK,
                  font=font)
        label = Image.new("RGB", (round(draw.textlength("latitude", font=font)) + 2, 16),
                          "#ffffff")
        ImageDraw.Draw(label).text((1, 0), "latitude", fill=_INK, font=font)
        label = label.rotate(90, expand=True)
        img.paste(label, (max(0, round(self.left - 80)),
                          round((self.top + self.bottom - label.height) / 2)))
        w = draw.textlength(title, font=big)
        draw.text(((self.left + self.right - w) / 2, self.top - 24), title, fill=_INK, font=big)


def _ticks(lo: float, hi: float) -> list[tuple[float, str]]:
    """Round tick values in ``[lo, hi]`` (about 5 to 10 of them) and their labels."""
    raw = (hi - lo) / 8
    power = 10 ** math.floor(math.log10(raw))
    step = next(m * power for m in (1, 2, 2.5, 5, 10) if m * power >= raw)
    decimals = max(0, -math.floor(math.log10(step) + 1e-9)) + (1 if step / power == 2.5 else 0)
    first = math.ceil(lo / step)
    values = [k * step for k in range(first, math.floor(hi / step) + 1)]
    return [(v, f"{v:.{decimals}f}") for v in values]


def _dashed(draw: Any, a: tuple[float, float], b: tuple[float, float], colour: str,
            width: int) -> None:
    """A dashed line from ``a`` to ``b`` (6 px on, 3 px off)."""
    length = math.hypot(b[0] - a[0], b[1] - a[1])
    if length == 0:
        return
    ux, uy = (b[0] - a[0]) / length, (b[1] - a[1]) / length
    start = 0.0
    while start < length:
        end = min(start + 6.0, length)
        draw.line((a[0] + ux * start, a[1] + uy * start, a[0] + ux * end, a[1] + uy * end),
                  fill=colour, width=width)
        start = end + 3.0


def _marker(draw: Any, marker: str, x: float, y: float, r: float, colour: Any) -> None:
    """One node marker: dot, triangle, square or diamond of half-size ``r`` pixels."""
    _markers(draw, marker, [[x, y]], r, colour)


def _markers(draw: Any, marker: str, xy: list[list[float]], r: float, colour: Any) -> None:
    """Markers of one style at pixel positions ``xy`` (dots of r <= 1 px in one call)."""
    if marker == "." and r <= 1.0:  # a point: matplotlib's "." is half the size of its "o"
        draw.point([(x, y) for x, y in xy], fill=colour)
        return
    for x, y in xy:
        if marker == ".":
            draw.ellipse((x - r / 2, y - r / 2, x + r / 2, y + r / 2), fill=colour)
        elif marker == "^":
            draw.polygon([(x, y - r), (x + r, y + r), (x - r, y + r)], fill=colour)
        elif marker == "s":
            draw.rectangle((x - r, y - r, x + r, y + r), fill=colour)
        else:  # "D"
            draw.polygon([(x, y - r), (x + r, y), (x, y + r), (x - r, y)], fill=colour)


def _legend(draw: Any, frame: _Frame, entries: list[tuple[str, Any, str]]) -> None:
    """The legend right of the map: one swatch and label per entry, in a grey frame."""
    if not entries:
        return
    font = _font(8)
    row, swatch = 17, 30
    x0 = frame.right + 0.01 * (frame.right - frame.left)
    y0 = frame.top
    width = swatch + 16 + max(draw.textlength(text, font=font) for _, _, text in entries)
    draw.rectangle((x0, y0, x0 + width, y0 + 6 + row * len(entries)), outline="#cccccc",
                   fill="#ffffff")
    for k, (kind, style, text) in enumerate(entries):
        y = y0 + 4 + row * k + row / 2
        if kind == "line":
            draw.line((x0 + 6, y, x0 + 6 + swatch, y), fill=style[0], width=style[1])
        elif kind == "dash":
            _dashed(draw, (x0 + 6, y), (x0 + 6 + swatch, y), style[0], style[1])
        else:
            marker, colour, diameter = style
            _marker(draw, marker, x0 + 6 + swatch / 2, y, max(1.5, diameter), colour)
        draw.text((x0 + swatch + 12, y - 6), text, fill=_INK, font=font)


@functools.cache
def _rgb(colour: str) -> tuple[int, int, int]:
    """``#rrggbb`` as the RGB tuple Pillow would parse it into."""
    return int(colour[1:3], 16), int(colour[3:5], 16), int(colour[5:7], 16)


@functools.cache
def _font(points: float) -> Any:
    """Pillow's built-in scalable font at ``points`` (converted to pixels at :data:`DPI`)."""
    from PIL import ImageFont

    return ImageFont.load_default(size=round(points * _PT))
