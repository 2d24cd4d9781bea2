"""``fetch-osm``: one aerodrome's raw OSM XML into a ``fetch-osm`` artifact.

The data comes from, in this order of precedence:

1. a local file, when the argument is an existing path (label: its stem);
2. a mirror folder holding ``<ICAO>.osm`` (``mirror=`` argument, else
   ``fetch_osm.mirror`` in the config, else ``$AIRGROUND_OSM_MIRROR``);
3. the Overpass API at ``fetch_osm.endpoint`` (see :mod:`pipeline.overpass`).

The artifact holds exactly one data file, ``extract.osm``: the bytes as read
or received. Before anything is written the XML is scanned (streaming) and
refused when it is empty, not OSM, truncated, or holds no ``aeroway=taxiway``
way. Skipping: a file or mirror source is fingerprinted by its sha256, so an
unchanged file reuses its artifact. An Overpass answer is only known after the
download, so an existing Overpass artifact for the same code, endpoint and
query is reused without any request; ``force=True`` downloads a fresh snapshot.
"""

from __future__ import annotations

import difflib
import hashlib
import io
import logging
import os
import re
import shutil
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import IO, Any

from pipeline.artifacts import Artifact, ArtifactStore, StageResult, sha256_file
from pipeline.config import Config, FetchOsmConfig, section_dict
from pipeline.errors import AirgroundError, FetchError, InputDataError, UsageError
from pipeline.overpass import RetryPolicy, aerodrome_query, post_query
from pipeline.progress import ProgressCallback, no_progress
from pipeline.stages import FETCH_OSM

log = logging.getLogger(__name__)

DATA_FILE = "extract.osm"
MIRROR_ENV = "AIRGROUND_OSM_MIRROR"
CODE_PATTERN = re.compile(r"^[A-Z0-9]{3,4}$")


@dataclass(frozen=True)
class OsmScan:
    """Figures from one streaming pass over an OSM XML document."""

    nodes: int
    ways: int
    relations: int
    taxiways: int
    aerodrome: str | None
    osm_base: str | None
    remark: str | None


@dataclass(frozen=True)
class Source:
    """Where one extract comes from (see :func:`resolve_source`)."""

    kind: str  # "file" | "mirror" | "overpass"
    code: str
    location: str  # the file path or the endpoint URL
    path: Path | None = None
    query: str | None = None
    mirror: str | None = None


def run_fetch_osm(store: ArtifactStore, cfg: Config, target: str, *,
                  mirror: str | Path | None = None, force: bool = False,
                  environ: Mapping[str, str] | None = None,
                  progress: ProgressCallback = no_progress) -> StageResult:
    """Read or download one aerodrome's OSM XML into a ``fetch-osm`` artifact.

    Parameters
    ----------
    store
        Where the artifact goes.
    cfg
        The configuration (its ``fetch_osm`` section is read).
    target
        An ICAO (4 characters) or IATA (3 characters) code, any case; or the
        path of an existing ``.osm`` file.
    mirror
        A mirror folder; wins over ``config.mirror`` and ``$AIRGROUND_OSM_MIRROR``.
    force
        Write a new artifact even when an up-to-date one exists (for Overpass:
        download again).
    environ
        Environment to read ``AIRGROUND_OSM_MIRROR`` from (default ``os.environ``).
    progress
        Receives the bytes downloaded.

    Raises
    ------
    UsageError
        The code does not look like an ICAO/IATA code, or a mirror is not a folder.
    InputDataError
        The file is missing, empty, not OSM XML, truncated, or has no taxiway.
    FetchError
        The mirror lacks the code, Overpass knows no such aerodrome, or the
        download failed after its retries.
    """
    config = cfg.fetch_osm
    source = resolve_source(target, config, mirror=mirror, environ=environ)
    if source.kind == "overpass":
        return _from_overpass(source, store, config, force, progress)
    return _from_file(source, store, force)


def resolve_source(target: str, config: FetchOsmConfig, *, mirror: str | Path | None = None,
                   environ: Mapping[str, str] | None = None) -> Source:
    """Decide where ``target`` is read from: file, mirror or Overpass (no I/O beyond stat).

    Raises
    ------
    UsageError, InputDataError, FetchError
        As documented in :func:`fetch_osm`.
    """
    path = Path(target).expanduser()
    if path.is_file():
        return Source("file", path.stem.strip().upper(), str(path.resolve()), path=path)
    if path.is_dir():
        raise UsageError(f"{target} is a folder; pass an ICAO code with --mirror {target}, "
                         f"or the path of one .osm file.")
    if os.sep in target or "/" in target or path.suffix.lower() in {".osm", ".xml"}:
        raise InputDataError(f"OSM file {target} does not exist; pass an existing .osm file "
                             f"or an ICAO code.")
    code = normalise_code(target)
    folder, origin = _mirror_folder(config, mirror, os.environ if environ is None else environ)
    if folder is not None:
        found = _mirror_file(folder, code, origin)
        return Source("mirror", code, str(found.resolve()), path=found,
                      mirror=str(folder.resolve()))
    return Source("overpass", code, config.endpoint,
                  query=aerodrome_query(code, config.timeout_s))


def normalise_code(text: str) -> str:
    """Upper-case an ICAO/IATA code, refusing anything else.

    >>> normalise_code(" lfpo ")
    'LFPO'
    """
    code = text.strip().upper()
    if not CODE_PATTERN.match(code):
        raise UsageError(f"{text!r} is neither an existing file nor an airport code; expected "
                         f"an ICAO code of 4 letters/digits (e.g. LFPO) or an IATA code of 3.")
    return code


def scan_osm(handle: IO[bytes], what: str,
             error: type[AirgroundError] = InputDataError) -> OsmScan:
    """Count nodes, ways, relations and taxiway ways in one streaming XML pass.

    Parameters
    ----------
    handle
        Binary stream of the document.
    what
        How messages name the document (a path, or "the answer from URL").
    error
        The exception class raised for unusable data.

    Raises
    ------
    error
        Empty, not XML, not ``<osm>``, or truncated; the message says where.
    """
    counts = {"node": 0, "way": 0, "relation": 0}
    taxiways = 0
    aerodrome: str | None = None
    osm_base: str | None = None
    remark: str | None = None
    root: ET.Element | None = None
    element_tags: dict[str, str] = {}
    try:
        for event, elem in ET.iterparse(handle, events=("start", "end")):
            if root is None:
                root = elem
                if elem.tag != "osm":
                    raise error(f"{what} is not OSM XML: its root element is <{elem.tag}>, "
                                f"expected <osm>; pass an OSM XML extract.")
                continue
            if event == "start":
                if elem.tag in counts:
                    element_tags = {}
                elif elem.tag == "tag":
                    element_tags[elem.get("k", "")] = elem.get("v", "")
                elif elem.tag == "meta" and osm_base is None:
                    osm_base = elem.get("osm_base")
                continue
            if elem.tag in counts:
                counts[elem.tag] += 1
                aeroway = element_tags.get("aeroway")
                taxiways += elem.tag == "way" and aeroway == "taxiway"
                if aeroway == "aerodrome" and aerodrome is None:
                    aerodrome = element_tags.get("name", "")
                root.clear()
            elif elem.tag == "remark":
                remark = (elem.text or "").strip()
    except ET.ParseError as exc:
        raise error(_parse_problem(what, exc)) from None
    return OsmScan(counts["node"], counts["way"], counts["relation"], taxiways, aerodrome,
                   osm_base, remark)


def _parse_problem(what: str, exc: ET.ParseError) -> str:
    line, column = exc.position
    text = str(exc).split(":")[0]
    if text in {"no element found", "unclosed token"} and line > 1:
        return (f"{what} is truncated (XML ends inside an element at line {line}, column "
                f"{column}); fetch it again.")
    return (f"{what} is not OSM XML ({text} at line {line}, column {column}); "
            f"pass an OSM XML extract.")


def _mirror_folder(config: FetchOsmConfig, option: str | Path | None,
                   environ: Mapping[str, str]) -> tuple[Path | None, str]:
    for value, origin in ((option, "--mirror"), (config.mirror, "fetch_osm.mirror"),
                          (environ.get(MIRROR_ENV) or None, MIRROR_ENV)):
        if value is None:
            continue
        folder = Path(value).expanduser()
        if not folder.is_dir():
            raise UsageError(f"OSM mirror {folder} (from {origin}) is not a folder; pass a "
                             f"folder of <ICAO>.osm files, or unset it to use Overpass.")
        return folder, origin
    return None, ""


def _mirror_file(folder: Path, code: str, origin: str) -> Path:
    for name in (f"{code}.osm", f"{code.lower()}.osm"):
        if (folder / name).is_file():
            return folder / name
    have = sorted(p.stem.upper() for p in folder.glob("*.osm"))
    close = difflib.get_close_matches(code, have, n=3, cutoff=0.5)
    hint = f"close matches: {', '.join(close)}; " if close else ""
    listing = ", ".join(have[:25]) + (f" and {len(have) - 25} more" if len(have) > 25 else "")
    raise FetchError(f"OSM mirror {folder} (from {origin}) has no {code}.osm; {hint}"
                     f"it has {listing or 'no .osm files'}. Pass another code or mirror.")


def _from_file(source: Source, store: ArtifactStore, force: bool) -> StageResult:
    assert source.path is not None
    if source.path.stat().st_size == 0:
        raise InputDataError(f"{source.path} is empty (0 bytes); pass a non-empty OSM XML "
                             f"extract.")
    digest = sha256_file(source.path)
    # The bytes are the input (extra inputs enter the fingerprint by their hash only): the
    # same extract read as a file or from a mirror is one artifact, so nothing goes stale.
    writer, done = store.begin(FETCH_OSM, source.code, config={},
                               extra_inputs={source.location: digest}, force=force)
    if done is not None:
        return done
    with source.path.open("rb") as handle:
        scan = scan_osm(handle, str(source.path))
    _require_taxiways(scan, str(source.path), InputDataError)
    with writer:
        shutil.copyfile(source.path, writer.path / DATA_FILE)
        if sha256_file(writer.path / DATA_FILE) != digest:
            raise InputDataError(f"{source.path} changed while it was read; run again.")
        result = store.finish(writer, _summary(source, scan, digest, source.path.stat().st_size))
    _log_scan(scan, source.location)
    return result


def _from_overpass(source: Source, store: ArtifactStore, config: FetchOsmConfig, force: bool,
                   progress: ProgressCallback) -> StageResult:
    assert source.query is not None
    if not force and (existing := _previous_download(store, source)) is not None:
        log.info("Reused %s/%s from %s (pass --force to download again)", FETCH_OSM.name,
                 existing.id, source.location)
        return StageResult(existing, reused=True)
    store.check_writable()  # before the download: its writer is made once the answer is in
    body = post_query(source.location, source.query, timeout_s=config.timeout_s,
                      policy=RetryPolicy(config.retries, config.backoff_s), progress=progress)
    what = f"the answer from {source.location}"
    if not body.strip():
        raise FetchError(f"{what} for {source.code} is empty (0 bytes of OSM XML); try later "
                         f"or another fetch_osm.endpoint.")
    scan = scan_osm(io.BytesIO(body), what, FetchError)
    if scan.remark and "error" in scan.remark.lower():
        raise FetchError(f"Overpass at {source.location} failed the query for {source.code}: "
                         f"{scan.remark}; raise fetch_osm.timeout_s or try later.")
    if scan.nodes + scan.ways + scan.relations == 0:
        kind = "IATA" if len(source.code) == 3 else "ICAO"
        raise FetchError(f"no aerodrome with {kind} code {source.code} on {source.location}; "
                         f"check the code (aeroway=aerodrome with icao/iata tag) or use --mirror.")
    _require_taxiways(scan, f"{what} for {source.code}", InputDataError)
    digest = hashlib.sha256(body).hexdigest()
    query_sha = hashlib.sha256(source.query.encode()).hexdigest()
    writer = store.writer(FETCH_OSM, source.code, config=section_dict(config),
                          extra_inputs={"overpass-query": query_sha, "overpass-answer": digest})
    with writer:
        (writer.path / DATA_FILE).write_bytes(body)
        result = store.finish(writer, _summary(source, scan, digest, len(body)))
    _log_scan(scan, source.location)
    return result


def _previous_download(store: ArtifactStore, source: Source) -> Artifact | None:
    for artifact in reversed(store.list(FETCH_OSM.name, source.code)):
        summary = artifact.summary
        if (summary.get("source_kind") == "overpass" and summary.get("source") == source.location
                and summary.get("query") == source.query
                and artifact.manifest.get("stage_version") == FETCH_OSM.version):
            try:
                return store.verify(artifact)
            except AirgroundError:
                continue
    return None


def _require_taxiways(scan: OsmScan, what: str, error: type[AirgroundError]) -> None:
    if scan.nodes + scan.ways + scan.relations == 0:
        raise error(f"{what} holds no OSM elements; pass an extract of an aerodrome.")
    if scan.taxiways == 0:
        raise error(f"{what} holds no aeroway=taxiway way ({scan.nodes:,} nodes, {scan.ways:,} "
                    f"ways); build-graph needs taxiways: pass another extract or airport.")


def _summary(source: Source, scan: OsmScan, digest: str, size: int) -> dict[str, Any]:
    figures = asdict(scan)
    figures.pop("remark")
    return {"icao": source.code, "source_kind": source.kind, "source": source.location,
            "query": source.query, "sha256": digest, "bytes": size, **figures}


def _log_scan(scan: OsmScan, where: str) -> None:
    log.info("Read %s: %s nodes, %s ways (%s taxiways), %s relations", where,
             f"{scan.nodes:,}", f"{scan.ways:,}", f"{scan.taxiways:,}", f"{scan.relations:,}")


# ------------------------------------------------------------------------- airport lists


def read_airport_list(path: str | Path) -> list[str]:
    """The airports of a list file: one ICAO code or ``.osm`` path a line.

    Blank lines and ``#`` comments are skipped; a relative ``.osm`` path is read
    relative to the list's folder; duplicates are dropped (first kept).

    Raises
    ------
    InputDataError
        The file cannot be read or names no airport.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputDataError(f"cannot read the airport list {path} ({exc}); pass a text file "
                             "with one ICAO code or .osm path a line.") from None
    found = []
    for line in lines:
        entry = line.split("#", 1)[0].strip()
        if not entry:
            continue
        local = path.parent / entry
        is_path = Path(entry).suffix.lower() in {".osm", ".xml"} or "/" in entry
        found.append(str(local) if is_path and not Path(entry).is_absolute() else entry)
    if not found:
        raise InputDataError(f"the airport list {path} names no airport; write one ICAO code "
                             "or .osm path a line.")
    return list(dict.fromkeys(found))


@dataclass(frozen=True)
class Fetched:
    """One airport of :func:`fetch_airports`: its artifact, or the error it failed with."""

    target: str
    result: StageResult | None
    error: str | None


def fetch_airports(store: ArtifactStore, cfg: Config, targets: list[str], *,
                   mirror: str | Path | None = None, force: bool = False,
                   sleep: Callable[[float], None] | None = None,
                   clock: Callable[[], float] | None = None,
                   progress: ProgressCallback = no_progress) -> list[Fetched]:
    """:func:`run_fetch_osm` over many airports, politely: one request at a time.

    Airports are fetched in order, one after the other; two Overpass downloads from one
    endpoint are at least ``execution.fetch_interval_s`` apart (a reused artifact, a
    mirror or a file makes no request and does not wait). Each download keeps its own
    retries (``fetch_osm.retries``). An airport that fails is reported with its error
    and the others are still fetched.
    """
    import time

    from pipeline.execution import error_line

    sleep = sleep or time.sleep
    clock = clock or time.monotonic
    last: dict[str, float] = {}
    out = []
    for k, target in enumerate(targets):
        try:
            source = resolve_source(target, cfg.fetch_osm, mirror=mirror)
            asks = source.kind == "overpass" and (force or _previous_download(store, source)
                                                  is None)
            if asks and source.location in last:
                sleep(max(0.0, last[source.location] + cfg.execution.fetch_interval_s - clock()))
            try:
                out.append(Fetched(target, run_fetch_osm(store, cfg, target, mirror=mirror,
                                                         force=force), None))
            finally:
                if asks:  # a failed download was a request too
                    last[source.location] = clock()
        except AirgroundError as exc:
            log.warning("%s: %s", target, error_line(exc))
            out.append(Fetched(target, None, error_line(exc)))
        progress("fetch-osm", k + 1, len(targets), airport=target)
    return out
