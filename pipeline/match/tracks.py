"""Surface tracks as users have them: read, check, and cut into flights.

The layout is xoolive/traffic's (and OpenSky state vectors'): one row per
position report with ``timestamp``, ``icao24``, ``callsign``, ``latitude``,
``longitude`` and, optionally, ``groundspeed`` (kt), ``track`` (deg),
``onground`` and ``altitude`` (ft). OpenSky's raw names are accepted too
(``time``, ``lat``, ``lon``, ``velocity`` in m/s, ``heading``,
``baroaltitude``), see :data:`ALIASES`.

Files are Parquet (``.parquet``, ``.pq``), CSV (``.csv``) or JSON lines
(``.jsonl``, ``.ndjson``, ``.json``), each optionally gzip-compressed
(``.gz``). Times are ISO strings or datetimes (UTC when naive) or epoch
seconds (epoch milliseconds when above 1e11).

A flight is one ``(icao24, callsign)`` pair over a continuous time window:
a new flight starts after a gap longer than ``match.flight_gap_s``. Rows with
``onground`` false are dropped before cutting (airborne reports are not
surface movements).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.cost_model import KNOT_M_S
from pipeline.errors import InputDataError

log = logging.getLogger(__name__)

REQUIRED = ("timestamp", "icao24", "latitude", "longitude")
OPTIONAL = ("callsign", "groundspeed", "track", "onground", "altitude")
# OpenSky state-vector names -> traffic names (velocity is m/s there, kt here).
ALIASES = {"time": "timestamp", "lat": "latitude", "lon": "longitude", "velocity": "groundspeed",
           "heading": "track", "baroaltitude": "altitude"}
SUFFIXES = {".parquet": "parquet", ".pq": "parquet", ".csv": "csv", ".jsonl": "json",
            ".ndjson": "json", ".json": "json"}


@dataclass(frozen=True)
class Flight:
    """One aircraft's reports over one continuous time window, sorted by time.

    Attributes
    ----------
    flight_id : str
        ``<icao24>-<callsign>-<UTC start, YYYYmmddTHHMMSS>``.
    icao24, callsign : str
    t : float64 [P]
        Seconds since the epoch.
    lat, lon : float64 [P]
    groundspeed_kt : float64 [P]
        NaN where not reported.
    track_deg : float64 [P] or None
        Ground track (degrees clockwise from north), NaN where not reported; None:
        the column was not given.
    """

    flight_id: str
    icao24: str
    callsign: str
    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    groundspeed_kt: np.ndarray
    track_deg: np.ndarray | None = None

    @property
    def n_points(self) -> int:
        return len(self.t)

    @property
    def track(self) -> np.ndarray:
        """The ground track of every report (NaN where not reported)."""
        return self.track_deg if self.track_deg is not None else np.full(len(self.t), np.nan)


def read_tracks(paths: Sequence[str | Path]) -> pd.DataFrame:
    """Read track files into one table of the traffic layout (``timestamp`` in epoch seconds).

    Raises
    ------
    InputDataError
        A missing or empty file, an unknown format, missing columns, or unparsable
        times or coordinates (the message names the file, the problem and the fix).
    """
    if not paths:
        raise InputDataError("no track file given; pass one or more Parquet, CSV or JSON "
                             "lines files of surface positions.")
    return pd.concat([read_track_file(Path(p)) for p in paths], ignore_index=True)


def read_track_file(path: Path) -> pd.DataFrame:
    """One track file into the traffic layout (see :func:`read_tracks`)."""
    if not path.is_file():
        raise InputDataError(f"track file {path} does not exist; check the path.")
    return normalise_tracks(_read_raw(path, _format_of(path)), path)


def normalise_tracks(frame: pd.DataFrame, path: Path | str = "tracks") -> pd.DataFrame:
    """A table in the traffic (or OpenSky) layout -> checked columns, epoch-second times.

    Raises
    ------
    InputDataError
        No rows, missing columns, unparsable times or coordinates (naming ``path``).
    """
    if frame.empty:
        raise InputDataError(f"track file {path} holds no rows; export the movements again "
                             "or leave the file out.")
    frame = _rename(frame, path)
    missing = [c for c in REQUIRED if c not in frame]
    if missing:
        raise InputDataError(
            f"track file {path} lacks column(s) {', '.join(missing)} (it has "
            f"{', '.join(map(str, frame.columns[:12]))}); give the traffic layout: "
            f"{', '.join(REQUIRED)} (+ {', '.join(OPTIONAL)}).")
    out = pd.DataFrame({"timestamp": parse_times(frame["timestamp"], path),
                        "icao24": frame["icao24"].astype(str).str.strip().str.lower()})
    out["callsign"] = (frame["callsign"].fillna("").astype(str).str.strip()
                       if "callsign" in frame else "")
    for column in ("latitude", "longitude"):
        out[column] = _numbers(frame[column], column, path)
    out["groundspeed"] = (pd.to_numeric(frame["groundspeed"], errors="coerce")
                          if "groundspeed" in frame else np.nan)
    out["track"] = (pd.to_numeric(frame["track"], errors="coerce") % 360.0
                    if "track" in frame else np.nan)
    out["onground"] = (_booleans(frame["onground"]) if "onground" in frame else True)
    return out


def _format_of(path: Path) -> str:
    suffixes = [s.lower() for s in path.suffixes]
    if suffixes and suffixes[-1] == ".gz":
        suffixes = suffixes[:-1]
    kind = SUFFIXES.get(suffixes[-1] if suffixes else "")
    if kind is None:
        raise InputDataError(f"track file {path} has an unknown format; name it .parquet, "
                             ".csv or .jsonl (optionally .gz).")
    return kind


def _read_raw(path: Path, kind: str) -> pd.DataFrame:
    if path.stat().st_size == 0:
        raise InputDataError(f"track file {path} is empty; export the movements again or "
                             "leave the file out.")
    try:
        if kind == "parquet":
            return pd.read_parquet(path)
        if kind == "csv":
            return pd.read_csv(path, compression="infer", low_memory=False)
        return pd.read_json(path, lines=True, compression="infer")
    except pd.errors.EmptyDataError:
        raise InputDataError(f"track file {path} is empty; export the movements again or "
                             "leave the file out.") from None
    except (ValueError, OSError, EOFError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputDataError(f"track file {path} cannot be read as {kind} ({first}); check "
                             "that the file is complete and its name matches its format.") \
            from None


def _rename(frame: pd.DataFrame, path: Path | str) -> pd.DataFrame:
    frame = frame.rename(columns={c: str(c).strip().lower() for c in frame.columns})
    renames = {old: new for old, new in ALIASES.items() if old in frame and new not in frame}
    frame = frame.rename(columns=renames)
    if "velocity" in renames:  # OpenSky: m/s
        frame["groundspeed"] = pd.to_numeric(frame["groundspeed"], errors="coerce") / KNOT_M_S
    if renames:
        log.debug("%s: read OpenSky columns %s", path, sorted(renames))
    return frame


def parse_times(values: pd.Series, path: Path | str = "tracks") -> np.ndarray:
    """Epoch seconds (float64) of ISO strings, datetimes or epoch numbers.

    >>> parse_times(pd.Series(["2024-05-01T10:00:00Z", "2024-05-01 10:00:04"])).tolist()
    [1714557600.0, 1714557604.0]
    >>> parse_times(pd.Series([1714557600000, 1714557604000])).tolist()
    [1714557600.0, 1714557604.0]
    """
    if pd.api.types.is_numeric_dtype(values) and not pd.api.types.is_bool_dtype(values):
        seconds = values.to_numpy(float)
        bad = ~np.isfinite(seconds)
        if bad.any():
            _bad_time(values, bad, path)
        return np.where(np.abs(seconds) > 1e11, seconds / 1000.0, seconds)
    parsed = pd.to_datetime(values, utc=True, errors="coerce", format="mixed")
    bad = parsed.isna().to_numpy()
    if bad.any():
        _bad_time(values, bad, path)
    return (parsed - pd.Timestamp(0, tz="UTC")).dt.total_seconds().to_numpy(float)


def _bad_time(values: pd.Series, bad: np.ndarray, path: Path | str) -> None:
    row = int(np.flatnonzero(bad)[0])
    raise InputDataError(
        f"track file {path}: timestamp {values.iloc[row]!r} in row {row + 1} cannot be read "
        f"({int(bad.sum())} such rows); give ISO times (2024-05-01T10:00:00Z) or epoch seconds.")


def _numbers(values: pd.Series, column: str, path: Path | str) -> np.ndarray:
    out = pd.to_numeric(values, errors="coerce").to_numpy(float)
    bad = ~np.isfinite(out)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise InputDataError(f"track file {path}: {column} {values.iloc[row]!r} in row "
                             f"{row + 1} is not a number ({int(bad.sum())} such rows); drop "
                             "reports without a position.")
    return out


def _booleans(values: pd.Series) -> np.ndarray:
    if pd.api.types.is_bool_dtype(values):
        return values.fillna(True).to_numpy(bool)
    text = values.astype(str).str.strip().str.lower()
    return ~text.isin({"false", "0", "no", "f", "0.0"})


def split_flights(tracks: pd.DataFrame, gap_s: float, min_points: int = 2) -> list[Flight]:
    """Cut a traffic-layout table into flights (see the module doc), sorted by start.

    Ground reports only (``onground``); duplicate timestamps of one aircraft keep
    the first report. Flights with fewer than ``min_points`` reports are dropped
    (counted in the log).
    """
    ground = tracks[tracks["onground"].to_numpy(bool)] if "onground" in tracks else tracks
    ground = ground.sort_values(["icao24", "callsign", "timestamp"], kind="stable")
    ground = ground.drop_duplicates(["icao24", "callsign", "timestamp"])
    flights, short = [], 0
    for (icao24, callsign), rows in ground.groupby(["icao24", "callsign"], sort=True):
        t = rows["timestamp"].to_numpy(float)
        cuts = np.flatnonzero(np.diff(t) > gap_s) + 1
        for part in np.split(np.arange(len(t)), cuts):
            if len(part) < min_points:
                short += 1
                continue
            sub = rows.iloc[part]
            start = pd.Timestamp(float(t[part[0]]), unit="s", tz="UTC")
            flights.append(Flight(
                flight_id=f"{icao24}-{callsign or 'NOCALL'}-{start:%Y%m%dT%H%M%S}",
                icao24=str(icao24), callsign=str(callsign), t=t[part],
                lat=sub["latitude"].to_numpy(float), lon=sub["longitude"].to_numpy(float),
                groundspeed_kt=sub["groundspeed"].to_numpy(float),
                track_deg=sub["track"].to_numpy(float) if "track" in sub else None))
    if short:
        log.info("Dropped %d track pieces with fewer than %d ground reports", short, min_points)
    flights.sort(key=lambda f: (f.t[0], f.flight_id))
    log.info("Cut %s reports into %d flights", f"{len(ground):,}", len(flights))
    return flights
