"""Reading surface tracks: formats, OpenSky names, flights, and one-line errors."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.cost_model import KNOT_M_S
from pipeline.errors import InputDataError
from pipeline.match.tracks import read_tracks, split_flights

T0 = 1714557600.0  # 2024-05-01T10:00:00Z


def _frame(n: int = 6, icao24: str = "3C6444", callsign: str = "DLH4AB ") -> pd.DataFrame:
    return pd.DataFrame({
        "timestamp": pd.to_datetime(T0 + 4.0 * np.arange(n), unit="s", utc=True),
        "icao24": icao24, "callsign": callsign,
        "latitude": 48.72 + 1e-5 * np.arange(n), "longitude": 2.37 + np.zeros(n),
        "groundspeed": np.full(n, 12.0), "track": 90.0, "onground": True, "altitude": 0.0})


@pytest.mark.parametrize("name", ["t.parquet", "t.csv", "t.csv.gz", "t.jsonl", "t.jsonl.gz"])
def test_every_format_reads_to_the_same_table(tmp_path: Path, name: str):
    frame, path = _frame(), tmp_path / name
    if name.endswith(".parquet"):
        frame.to_parquet(path)
    elif ".csv" in name:
        frame.to_csv(path, index=False)
    else:
        frame.assign(timestamp=frame["timestamp"].astype(str)).to_json(path, orient="records",
                                                                       lines=True)
    table = read_tracks([path])
    assert table["timestamp"].tolist() == [T0 + 4.0 * k for k in range(6)]
    assert table["icao24"].unique().tolist() == ["3c6444"]  # lower case, as OpenSky
    assert table["callsign"].unique().tolist() == ["DLH4AB"]  # stripped
    assert np.allclose(table["groundspeed"], 12.0)
    if name.endswith(".gz"):
        with gzip.open(path, "rb") as handle:  # really compressed
            assert handle.read(1)


def test_opensky_state_vector_names_and_units(tmp_path: Path):
    raw = pd.DataFrame({"time": (T0 + 4.0 * np.arange(5)).astype(int), "icao24": "abc123",
                        "lat": 48.7, "lon": 2.3, "velocity": 10.0, "heading": 45.0,
                        "onground": [True, True, True, False, False], "callsign": "AFR1"})
    path = tmp_path / "states.csv"
    raw.to_csv(path, index=False)
    table = read_tracks([path])
    assert np.allclose(table["groundspeed"], 10.0 / KNOT_M_S)  # m/s -> kt
    assert table["onground"].tolist() == [True, True, True, False, False]
    flights = split_flights(table, gap_s=600.0)
    assert [f.n_points for f in flights] == [3]  # airborne reports are not surface movement
    assert np.allclose(flights[0].track, 45.0)  # heading -> track


def test_the_ground_track_reaches_the_flights_and_may_be_missing(tmp_path: Path):
    frame = _frame().assign(track=[90.0, 450.0, -90.0, None, 0.0, 359.0])
    frame.to_csv(tmp_path / "t.csv", index=False)
    frame.drop(columns="track").to_csv(tmp_path / "bare.csv", index=False)
    (with_track,) = split_flights(read_tracks([tmp_path / "t.csv"]), gap_s=600.0)
    assert np.allclose(with_track.track, [90.0, 90.0, 270.0, np.nan, 0.0, 359.0],
                       equal_nan=True)  # wrapped to [0, 360), a blank is NaN
    (bare,) = split_flights(read_tracks([tmp_path / "bare.csv"]), gap_s=600.0)
    assert np.isnan(bare.track).all() and len(bare.track) == 6


def test_flights_are_cut_by_aircraft_callsign_and_gap():
    a = _frame(5, "aaaaaa", "X1")
    b = _frame(5, "aaaaaa", "X1").assign(timestamp=lambda f: f["timestamp"]
                                          + pd.Timedelta(hours=2))
    c = _frame(4, "bbbbbb", "Y2")
    table = pd.concat([a, b, c]).assign(
        timestamp=lambda f: (f["timestamp"] - pd.Timestamp(0, tz="UTC")).dt.total_seconds())
    flights = split_flights(table, gap_s=900.0, min_points=5)
    assert [(f.icao24, f.callsign, f.n_points) for f in flights] == [
        ("aaaaaa", "X1", 5), ("aaaaaa", "X1", 5)]  # bbbbbb has 4 < 5 reports
    assert flights[0].flight_id == "aaaaaa-X1-20240501T100000"
    assert flights[1].t[0] - flights[0].t[0] == 7200.0


def test_epoch_milliseconds_and_iso_strings_agree(tmp_path: Path):
    ms = _frame().assign(timestamp=lambda f: (T0 + 4.0 * np.arange(6)) * 1000)
    iso = _frame().assign(timestamp=lambda f: f["timestamp"].dt.strftime("%Y-%m-%dT%H:%M:%SZ"))
    ms.to_csv(tmp_path / "ms.csv", index=False)
    iso.to_csv(tmp_path / "iso.csv", index=False)
    assert read_tracks([tmp_path / "ms.csv"])["timestamp"].tolist() == \
        read_tracks([tmp_path / "iso.csv"])["timestamp"].tolist()


def test_missing_columns_name_the_file_and_the_layout(tmp_path: Path):
    path = tmp_path / "bad.csv"
    _frame().drop(columns=["latitude", "icao24"]).to_csv(path, index=False)
    with pytest.raises(InputDataError) as err:
        read_tracks([path])
    message = str(err.value)
    assert "bad.csv" in message and "icao24, latitude" in message
    assert "timestamp, icao24, latitude, longitude" in message and "\n" not in message


def test_unparsable_time_names_value_and_row(tmp_path: Path):
    path = tmp_path / "times.csv"
    _frame().assign(timestamp=["2024-05-01T10:00:00Z", "soon", *["2024-05-01T10:00:08Z"] * 4]
                    ).to_csv(path, index=False)
    with pytest.raises(InputDataError, match=r"timestamp 'soon' in row 2 cannot be read"):
        read_tracks([path])


@pytest.mark.parametrize(("content", "expected"), [
    (b"", "is empty"),
    (b"timestamp,icao24,latitude,longitude\n", "holds no rows"),
])
def test_empty_files(tmp_path: Path, content: bytes, expected: str):
    path = tmp_path / "empty.csv"
    path.write_bytes(content)
    with pytest.raises(InputDataError, match=expected):
        read_tracks([path])


def test_unknown_format_missing_file_and_corrupt_gzip(tmp_path: Path):
    with pytest.raises(InputDataError, match="unknown format"):
        (tmp_path / "t.xlsx").write_text("x")
        read_tracks([tmp_path / "t.xlsx"])
    with pytest.raises(InputDataError, match="does not exist"):
        read_tracks([tmp_path / "nope.parquet"])
    (tmp_path / "cut.jsonl.gz").write_bytes(gzip.compress(
        json.dumps({"timestamp": T0}).encode())[:12])
    with pytest.raises(InputDataError, match="cannot be read as json"):
        read_tracks([tmp_path / "cut.jsonl.gz"])
