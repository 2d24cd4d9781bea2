"""Checks on PNG figures by their decoded pixels, so that a blank image fails.

A figure test reads the image back (matplotlib's PNG reader), asserts that a
fair share of it is not background and, where it draws something in a known
colour (a route, a segment type), that enough pixels have that colour: more
than its legend swatch alone would give.

>>> import numpy as np
>>> img = np.full((4, 4, 3), 255, np.uint8)
>>> img[0, :2] = (214, 39, 40)
>>> colour_pixels(img, "#d62728"), float(ink_share(img))
(2, 0.125)
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib.colors as mcolors
import matplotlib.image as mpimg
import numpy as np

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def read_rgb(path: str | Path) -> np.ndarray:
    """The PNG's pixels as uint8 ``[H, W, 3]`` (alpha dropped; fails on a non-PNG file)."""
    path = Path(path)
    assert path.read_bytes()[:8] == PNG_MAGIC, f"{path} is not a PNG"
    img = mpimg.imread(path)
    if img.dtype != np.uint8:
        img = np.round(img * 255).astype(np.uint8)
    return img[..., :3]


def colour_pixels(img: np.ndarray, colour: str, tol: int = 6) -> int:
    """Pixels within ``tol`` (per channel, of 255) of a matplotlib colour."""
    rgb = np.round(np.array(mcolors.to_rgb(colour)) * 255).astype(int)
    return int((np.abs(img.astype(int) - rgb).max(axis=-1) <= tol).sum())


def over_white(colour: str, alpha: float) -> str:
    """The colour that ``colour`` drawn with ``alpha`` over a white background shows."""
    r, g, b = (alpha * c + (1.0 - alpha) for c in mcolors.to_rgb(colour))
    return mcolors.to_hex((r, g, b))


def ink_share(img: np.ndarray) -> float:
    """Share of pixels that differ from the most common colour (the background)."""
    rgb = img.reshape(-1, 3).astype(np.uint32)
    key = (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]  # one int per colour: a fast count
    values, counts = np.unique(key, return_counts=True)
    return float((key != values[np.argmax(counts)]).mean())


def assert_drawn(path: str | Path, colours: Mapping[str, int] | None = None,
                 min_ink: float = 0.01) -> np.ndarray:
    """Assert the figure is not blank and shows each colour on at least that many pixels.

    Returns the decoded ``[H, W, 3]`` image for further checks.
    """
    img = read_rgb(path)
    share = ink_share(img)
    assert share >= min_ink, f"{path}: only {share:.2%} of the pixels are not background"
    for colour, least in (colours or {}).items():
        seen = colour_pixels(img, colour)
        assert seen >= least, f"{path}: {seen} pixels of {colour}, expected at least {least}"
    return img
