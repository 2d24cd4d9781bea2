"""Headless Debian chromium for the page tests: find it, dump a page's DOM after its scripts
ran, read the SVG paths Leaflet drew (a helper module, not a test module)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")


def chromium() -> str:
    for name in CHROMIUM_NAMES:
        if found := shutil.which(name):
            return found
    reason = "no chromium on PATH (apt-get install chromium; `make browser`)"
    if os.environ.get("CI", "").lower() in {"1", "true", "yes"}:
        pytest.fail(reason)
    pytest.skip(reason)


def dump_dom(url: str, profile: Path) -> str:
    """The page's DOM after its scripts ran (Leaflet draws SVG paths into it)."""
    out = subprocess.run(
        [chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
         "--no-first-run", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", f"--user-data-dir={profile}", "--virtual-time-budget=10000",
         "--window-size=1200,900", "--dump-dom", url],
        capture_output=True, text=True, timeout=120, check=False)
    assert "<body" in out.stdout, f"chromium printed no page: {out.stderr[-500:]}"
    return out.stdout


def svg_paths(dom: str, cls: str) -> list[list[float]]:
    """The numbers of the ``d`` attribute of every SVG path of class ``cls``."""
    found = []
    for tag in re.findall(r"<path [^>]*>", dom):
        if re.search(rf'class="[^"]*\b{cls}\b', tag):
            d = re.search(r'\sd="([^"]*)"', tag)
            found.append([float(x) for x in re.findall(r"-?\d+(?:\.\d+)?", d.group(1))]
                         if d else [])
    return found
