"""Versioned, atomic, hash-checked artifacts on disk (docs/design.md §2).

An artifact is a folder ``<root>/<stage>/<label>-<fingerprint[:10]>/`` holding
its data files and a ``manifest.json`` written last. Writers build the folder
under ``<root>/.tmp/`` and rename it into place, so a crash or Ctrl-C never
leaves a half-written artifact. Readers check the manifest version, the
stage's data schema version and every file's sha256, and refuse with a
message that names the stage to re-run.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import functools
import hashlib
import json
import logging
import os
import platform
import shutil
import subprocess
import time
import uuid
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: commits are not serialised
    fcntl = None  # type: ignore[assignment]

from pipeline import __version__, stages
from pipeline.errors import ArtifactError
from pipeline.paths import check_writable
from pipeline.stages import Stage

if TYPE_CHECKING:
    import pandas as pd

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"
MANIFEST_VERSION = 1
# A --force commit sets the previous artifact aside as ``<root>/.tmp/old-<hex>`` (see
# ArtifactWriter._swap_in); ``<root>/.commit.lock`` serialises commits and recovery.
OLD_PREFIX = "old-"
COMMIT_LOCK = ".commit.lock"
# The schema version of each stage's data that this airground reads (the stage records of
# pipeline/stages.py). Another version is "unreadable" in ``ArtifactStore.state``.
SCHEMA_VERSIONS = {s.name: s.schema_version for s in stages.ALL}
# Folders of the root that hold no artifacts: temporary folders, and the caches
# (cost-to-go tables, docs/design.md §4), which are remade on demand.
TMP, CACHE = ".tmp", "cache"
LEFTOVER_MAX_AGE_S = 86_400.0  # every CLI start removes leftovers older than a day
# Data stages: a newer artifact of the same label supersedes the older one (see stages.py).
SUPERSEDING_STAGES = frozenset(s.name for s in stages.SUPERSEDING)
_PACKAGES = ("numpy", "pandas", "pyarrow", "osmium", "networkx", "scipy", "torch", "torchrl",
             "tensordict", "pydantic", "pyyaml")


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def fingerprint(stage: str, stage_version: int, config: Mapping[str, Any],
                inputs: Sequence[str], schema_version: int = 1, label: str = "") -> str:
    """Hash of a stage's config section, its inputs' fingerprints, version, schema and label.

    >>> a = fingerprint("route", 1, {"k": 1}, ["x"])
    >>> a == fingerprint("route", 1, {"k": 1}, ["x"]) != fingerprint("route", 2, {"k": 1}, ["x"])
    True
    >>> a != fingerprint("route", 1, {"k": 1}, ["x"], schema_version=2)
    True
    """
    payload = json.dumps({"stage": stage, "stage_version": stage_version, "config": config,
                          "inputs": list(inputs), "schema_version": schema_version,
                          "label": label},
                         sort_keys=True, default=str)
    return hashlib.sha256(payload.encode()).hexdigest()


@dataclass(frozen=True)
class Artifact:
    """A committed artifact folder and its manifest."""

    path: Path
    manifest: dict[str, Any]
    by_latest: bool = False  # found as ``latest`` (not named by id or path)

    @property
    def stage(self) -> str:
        return str(self.manifest["stage"])

    @property
    def id(self) -> str:
        return str(self.manifest["artifact_id"])

    @property
    def label(self) -> str:
        return str(self.manifest["label"])

    @property
    def fingerprint(self) -> str:
        return str(self.manifest["fingerprint"])

    @property
    def config(self) -> dict[str, Any]:
        return dict(self.manifest.get("config", {}))

    @property
    def summary(self) -> dict[str, Any]:
        return dict(self.manifest.get("summary", {}))

    def file(self, name: str) -> Path:
        """Path of one output file; refuses a name the manifest does not list."""
        if name not in self.manifest["outputs"]:
            raise ArtifactError(
                f"artifact {self.stage}/{self.id} has no file {name!r} "
                f"(it has {', '.join(sorted(self.manifest['outputs']))}); "
                f"re-run `airground {self.stage}` with the current version."
            )
        return self.path / name

    def read_table(self, name: str) -> pd.DataFrame:
        """Read one Parquet table of the artifact."""
        import pandas as pd  # imported when a table is read: the CLI starts without pandas

        return pd.read_parquet(self.file(name))

    def read_json(self, name: str) -> Any:
        return json.loads(self.file(name).read_text(encoding="utf-8"))

    def ref(self) -> dict[str, str]:
        """How a downstream manifest records this artifact as an input."""
        return {"stage": self.stage, "artifact_id": self.id, "fingerprint": self.fingerprint}


class ArtifactWriter:
    """Builds one artifact in a temporary folder; ``commit`` writes the manifest and renames.

    ``fingerprint`` and ``artifact_id`` are known before any work, so a stage
    can look for an up-to-date artifact (``ArtifactStore.find``) and skip; the
    store is checked writable then too, so no work is done that could not be kept.
    Use as a context manager (the folder is made on entry): leaving the block
    with an exception (or Ctrl-C) removes the temporary folder and leaves no
    artifact.
    """

    def __init__(self, store: ArtifactStore, stage: str, label: str, *, stage_version: int,
                 schema_version: int, config: Mapping[str, Any],
                 inputs: Sequence[Artifact] = (), extra_inputs: Mapping[str, str] | None = None):
        store.check_writable()
        self.store = store
        self.stage = stage
        self.label = _safe_label(label)
        self.stage_version = stage_version
        self.schema_version = schema_version
        self.config = dict(config)
        self.inputs = list(inputs)
        self.extra_inputs = dict(extra_inputs or {})
        self.fingerprint = fingerprint(
            stage, stage_version, self.config,
            # files enter by their content hash, not by the path they were read from
            [a.fingerprint for a in self.inputs] + sorted(self.extra_inputs.values()),
            schema_version, self.label,
        )
        self.artifact_id = f"{self.label}-{self.fingerprint[:10]}"
        self.path = store.root / ".tmp" / f"{stage}-{self.artifact_id}-{uuid.uuid4().hex[:8]}"
        self._rows: dict[str, int | None] = {}
        self.summary: dict[str, Any] = {}
        self._committed: Artifact | None = None
        self._lock: int | None = None

    def __enter__(self) -> ArtifactWriter:
        self.path.mkdir(parents=True)
        self._lock = _lock_folder(self.path)  # in use: not a leftover for ``status --clean``
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if self._committed is None:
            shutil.rmtree(self.path, ignore_errors=True)
        if self._lock is not None:
            os.close(self._lock)
            self._lock = None

    def write_table(self, name: str, frame: pd.DataFrame) -> Path:
        """Write a typed Parquet table and record its row count."""
        target = self.path / name
        target.parent.mkdir(parents=True, exist_ok=True)
        frame.to_parquet(target, index=False)
        self._rows[name] = len(frame)
        return target

    def write_json(self, name: str, obj: Any) -> Path:
        target = self.path / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n",
                          encoding="utf-8")
        return target

    def record_rows(self, name: str, rows: int) -> None:
        """Row count of a file written directly into ``self.path``."""
        self._rows[name] = rows

    def commit(self) -> Artifact:
        """Hash every file, write the manifest last, rename into place atomically."""
        outputs = {}
        for file in sorted(p for p in self.path.rglob("*") if p.is_file()):
            name = file.relative_to(self.path).as_posix()
            outputs[name] = {"sha256": sha256_file(file), "bytes": file.stat().st_size,
                             "rows": self._rows.get(name)}
        manifest = {
            "manifest_version": MANIFEST_VERSION,
            "schema_version": self.schema_version,
            "stage": self.stage,
            "stage_version": self.stage_version,
            "artifact_id": self.artifact_id,
            "label": self.label,
            "fingerprint": self.fingerprint,
            "created_at": dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds"),
            "tool": {"name": "airground", "version": __version__},
            "packages": package_versions(),
            "git_commit": git_commit(),
            "config": self.config,
            "inputs": [a.ref() for a in self.inputs]
            + [{"stage": "file", "artifact_id": k, "fingerprint": v}
               for k, v in sorted(self.extra_inputs.items())],
            "outputs": outputs,
            "summary": self.summary,
        }
        (self.path / MANIFEST).write_text(
            json.dumps(manifest, indent=2, sort_keys=True, default=str) + "\n", encoding="utf-8")
        final = self.store.root / self.stage / self.artifact_id
        final.parent.mkdir(parents=True, exist_ok=True)
        with self.store.commit_lock():
            trash = self._swap_in(final)
        if trash is not None:
            shutil.rmtree(trash, ignore_errors=True)
        self._committed = Artifact(final, manifest)
        log.info("Wrote artifact %s/%s (%d files)", self.stage, self.artifact_id, len(outputs))
        return self._committed

    def _swap_in(self, final: Path) -> Path | None:
        """Move the new folder to ``final``; an old one there goes to ``.tmp/old-*`` first.

        Called under the store's commit lock. Between the two renames the old artifact
        lives only as ``.tmp/old-*``: a failure or Ctrl-C there puts it back at once, and a
        crash (nothing runs) is repaired by :meth:`ArtifactStore.recover` on the next open.
        Returns the old folder to delete, if any.
        """
        trash = None
        try:
            if final.exists():  # --force
                trash = self.store.root / ".tmp" / f"{OLD_PREFIX}{uuid.uuid4().hex[:8]}"
                os.replace(final, trash)
            os.replace(self.path, final)
        except BaseException as exc:
            if trash is not None and not final.exists():
                with contextlib.suppress(OSError):  # else recover() puts it back later
                    os.replace(trash, final)
            if isinstance(exc, OSError):
                raise ArtifactError(
                    f"could not move {self.path} into place at {final} ({exc}); the previous "
                    f"artifact is unchanged. Re-run `airground {self.stage}`.") from None
            raise
        return trash


@dataclass(frozen=True)
class StageResult:
    """What every stage's ``run_<stage>`` returns: its artifact, and whether it was reused."""

    artifact: Artifact
    reused: bool

    @property
    def summary(self) -> dict[str, Any]:
        """The manifest's summary of the artifact (the stage's headline figures)."""
        return self.artifact.summary


class ArtifactStore:
    """All artifacts under one root folder."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self._recovered = False

    @contextlib.contextmanager
    def commit_lock(self) -> Iterator[None]:
        """Hold the store's commit lock (an ``flock`` on ``<root>/.commit.lock``).

        The kernel drops the lock when its holder dies, so a crashed commit never
        blocks the next one.
        """
        self.root.mkdir(parents=True, exist_ok=True)
        with (self.root / COMMIT_LOCK).open("a") as handle:
            if fcntl is not None:
                fcntl.flock(handle, fcntl.LOCK_EX)
            yield

    def recover(self) -> list[Path]:
        """Put back the old artifacts a crashed ``--force`` commit left in ``.tmp/old-*``.

        Under the commit lock, an ``old-*`` folder whose artifact path is empty is the
        only copy of that artifact (a commit died between its two renames): it is moved
        back. One whose artifact path is taken was replaced: it is deleted.

        Returns
        -------
        list of Path
            The artifact folders put back.
        """
        tmp = self.root / TMP
        if not any(tmp.glob(f"{OLD_PREFIX}*")):
            return []
        restored = []
        with self.commit_lock():
            for old in sorted(tmp.glob(f"{OLD_PREFIX}*")):
                manifest = _read_manifest(old)
                if manifest is None:
                    continue  # not an artifact (listed by status as a leftover)
                final = self.root / str(manifest["stage"]) / str(manifest["artifact_id"])
                if final.exists():
                    shutil.rmtree(old, ignore_errors=True)
                    continue
                final.parent.mkdir(parents=True, exist_ok=True)
                os.replace(old, final)
                log.warning("Restored %s/%s, set aside by an interrupted --force commit",
                            manifest["stage"], manifest["artifact_id"])
                restored.append(final)
        return restored

    def _recover_once(self) -> None:
        if not self._recovered:
            self._recovered = True
            with contextlib.suppress(OSError):  # a read-only store: nothing to repair here
                self.recover()

    def check_writable(self) -> None:
        """Refuse, before any work, a root (or ``.tmp``) that cannot take a new artifact.

        Raises
        ------
        UsageError
            The root is a file, lies under a file, or is not writable.
        """
        fix = "pass --artifacts DIR (or set AIRGROUND_ARTIFACTS) naming a writable folder"
        check_writable(self.root, "artifacts folder", folder=True, fix=fix)
        if (self.root / ".tmp").exists():
            check_writable(self.root / ".tmp", "artifacts folder", folder=True, fix=fix)

    def writer(self, stage: str | Stage, label: str, **kwargs: Any) -> ArtifactWriter:
        """A writer for one artifact; a :class:`~pipeline.stages.Stage` gives its versions."""
        if isinstance(stage, Stage):
            kwargs = {"stage_version": stage.version, "schema_version": stage.schema_version,
                      **kwargs}
            stage = stage.name
        return ArtifactWriter(self, stage, label, **kwargs)

    def begin(self, stage: Stage, label: str, *, config: Mapping[str, Any],
              inputs: Sequence[Artifact] = (), extra_inputs: Mapping[str, str] | None = None,
              force: bool = False) -> tuple[ArtifactWriter, StageResult | None]:
        """Start a stage's artifact: its writer, and the up-to-date artifact when one exists.

        The one find / skip-if-up-to-date step of every stage: when an intact artifact
        with the writer's fingerprint exists (and not ``force``), it is returned as a
        reused :class:`StageResult` and the stage does no work; otherwise the stage
        writes into the writer and ends with :meth:`finish`.
        """
        writer = self.writer(stage, label, config=config, inputs=inputs,
                             extra_inputs=extra_inputs)
        existing = None if force else self.find(stage.name, writer.fingerprint)
        if existing is None:
            return writer, None
        log.info("%s %s is up to date (%s); use --force to redo it", stage.name, writer.label,
                 existing.id)
        return writer, StageResult(existing, reused=True)

    @staticmethod
    def finish(writer: ArtifactWriter, summary: Mapping[str, Any] | None = None) -> StageResult:
        """Commit a writer (with its manifest summary) into a new :class:`StageResult`."""
        if summary is not None:
            writer.summary = dict(summary)
        return StageResult(writer.commit(), reused=False)

    def iter_stage(self, stage: str) -> Iterator[Path]:
        self._recover_once()
        folder = self.root / stage
        if folder.is_dir():
            yield from (p for p in sorted(folder.iterdir()) if p.is_dir())

    def stages(self) -> list[str]:
        if not self.root.is_dir():
            return []
        return sorted(p.name for p in self.root.iterdir()
                      if p.is_dir() and p.name not in (TMP, CACHE))

    def broken(self, stage: str) -> list[Path]:
        """Folders of a stage without a readable manifest: not artifacts (``status`` lists
        them; remove them or re-run the stage)."""
        return [p for p in self.iter_stage(stage) if _read_manifest(p) is None]

    def leftovers(self) -> list[Leftover]:
        """What ``.tmp`` holds that no running command is using.

        Unfinished artifacts of a killed command (``unfinished``), previous artifacts a
        crashed ``--force`` left (``old copy``, once :meth:`recover` had its say), and
        training checkpoints (``checkpoint``, what ``train --resume`` continues from).
        A writer's folder is in use while its ``flock`` is held.
        """
        self._recover_once()
        tmp = self.root / TMP
        if not tmp.is_dir():
            return []
        found = []
        now = time.time()
        for entry in sorted(tmp.iterdir()):
            if entry.name == "checkpoints" and entry.is_dir():
                found += [Leftover(f, "checkpoint", _bytes(f), now - f.stat().st_mtime)
                          for f in sorted(entry.iterdir())]
                continue
            if entry.is_dir() and _in_use(entry):
                continue
            kind = "old copy" if entry.name.startswith(OLD_PREFIX) else "unfinished"
            found.append(Leftover(entry, kind, _bytes(entry), now - entry.stat().st_mtime))
        return found

    def listing(self) -> list[dict[str, Any]]:
        """Every artifact and broken folder, stage by stage: what ``airground status`` lists.

        One row each: ``stage``, ``artifact`` (id or folder name), ``path``, ``created_at``
        (None for a broken folder) and ``state`` (:meth:`state`, or ``broken`` for a folder
        without a readable manifest).
        """
        rows: list[dict[str, Any]] = []
        for stage in self.stages():
            for artifact in self.list(stage):
                rows.append({"stage": stage, "artifact": artifact.id, "path": str(artifact.path),
                             "created_at": artifact.manifest.get("created_at"),
                             "state": self.state(artifact)})
            rows += [{"stage": stage, "artifact": p.name, "path": str(p), "created_at": None,
                      "state": "broken"} for p in self.broken(stage)]
        return rows

    def clean(self, older_than_s: float | None = None) -> list[Leftover]:
        """Remove the :meth:`leftovers` (those older than ``older_than_s`` only, when given;
        checkpoints then stay, for ``--resume``). Returns what was removed."""
        removed = [item for item in self.leftovers()
                   if older_than_s is None or (item.kind != "checkpoint"
                                               and item.age_s >= older_than_s)]
        if not removed:
            return []
        with self.commit_lock():  # an old copy is not taken from a commit in progress
            for item in removed:
                if item.path.is_dir():
                    shutil.rmtree(item.path, ignore_errors=True)
                else:
                    item.path.unlink(missing_ok=True)
        return removed

    def list(self, stage: str, label: str | None = None) -> list[Artifact]:
        """Readable artifacts of a stage (manifest parses), oldest first."""
        found = []
        for path in self.iter_stage(stage):
            manifest = _read_manifest(path)
            if manifest is None or (label and manifest.get("label") != label.upper()):
                continue
            found.append(Artifact(path, manifest))
        return sorted(found, key=lambda a: str(a.manifest.get("created_at", "")))

    def find(self, stage: str, fp: str) -> Artifact | None:
        """The committed, intact artifact with this fingerprint, if any (for skipping)."""
        for artifact in self.list(stage):
            if artifact.fingerprint == fp:
                try:
                    return self.verify(artifact)
                except ArtifactError:
                    return None
        return None

    def resolve(self, stage: str | Stage, ref: str = "latest", *, label: str | None = None,
                schema_version: int | None = None) -> Artifact:
        """Find an artifact by ``latest``, id or path, and verify it.

        With a :class:`~pipeline.stages.Stage`, its schema version is required.

        Raises
        ------
        ArtifactError
            Nothing matches, or the match is corrupt or of another schema.
        """
        if isinstance(stage, Stage):
            schema_version = stage.schema_version if schema_version is None else schema_version
            stage = stage.name
        path = Path(ref)
        if ref != "latest" and path.is_dir():
            manifest = _read_manifest(path)
            if manifest is None:
                raise ArtifactError(f"{path} has no readable {MANIFEST}; it is not a complete "
                                    f"artifact. Re-run `airground {stage}`.")
            artifact = Artifact(path, manifest)
        else:
            candidates = self.list(stage, label)
            if ref != "latest":
                exact = [a for a in candidates if a.id == ref]
                candidates = exact or [a for a in candidates if a.id.startswith(ref)]
                ids = sorted({a.id for a in candidates})
                if len(ids) > 1:
                    raise ArtifactError(
                        f"{ref!r} matches {len(ids)} {stage} artifacts ({', '.join(ids)}); "
                        "pass a longer prefix of the one you mean.")
            if not candidates:
                which = "no artifact" if ref == "latest" else f"no artifact {ref!r}"
                scope = f" for {label}" if label else ""
                raise ArtifactError(f"{which} of stage {stage}{scope} in {self.root}; run "
                                    f"`airground {stage}` first (or pass --artifacts DIR).")
            artifact = dataclasses.replace(candidates[-1], by_latest=ref == "latest")
        if artifact.manifest.get("stage") != stage:
            raise ArtifactError(f"{artifact.path} is a {artifact.manifest.get('stage')} artifact, "
                                f"not {stage}; pass a {stage} artifact.")
        self.verify(artifact)
        if schema_version is not None and artifact.manifest.get("schema_version") != schema_version:
            raise ArtifactError(
                f"artifact {stage}/{artifact.id} has schema version "
                f"{artifact.manifest.get('schema_version')}, this airground reads version "
                f"{schema_version}; re-run `airground {stage} --force`.")
        return artifact

    def verify(self, artifact: Artifact) -> Artifact:
        """Check manifest version and every listed file's size and sha256."""
        manifest = artifact.manifest
        stage = manifest.get("stage", "?")
        if manifest.get("manifest_version") != MANIFEST_VERSION:
            raise ArtifactError(f"artifact {artifact.path} has manifest version "
                                f"{manifest.get('manifest_version')!r}, expected "
                                f"{MANIFEST_VERSION}; re-run `airground {stage} --force`.")
        for name, info in manifest.get("outputs", {}).items():
            file = artifact.path / name
            if not file.is_file():
                raise ArtifactError(f"artifact {stage}/{artifact.id} is missing {name}; "
                                    f"{_rerun_hint(artifact)}.")
            if file.stat().st_size != info["bytes"] or sha256_file(file) != info["sha256"]:
                raise ArtifactError(f"artifact {stage}/{artifact.id} is corrupt: {name} does not "
                                    f"match its sha256 in {MANIFEST}; {_rerun_hint(artifact)}.")
        return artifact

    def state(self, artifact: Artifact, *, superseded: bool = True) -> str:
        """``ok``, ``unreadable``, ``corrupt`` or ``stale``.

        Unreadable: a manifest or stage schema version this airground does not read
        (:data:`SCHEMA_VERSIONS`). Stale: an input is gone, corrupt or stale itself, or
        (with ``superseded``) an input of a data stage (:data:`SUPERSEDING_STAGES`) has a
        newer artifact of the same label, i.e. the data it was made from was rebuilt since.
        """
        manifest = artifact.manifest
        known = SCHEMA_VERSIONS.get(str(manifest.get("stage")), manifest.get("schema_version"))
        if manifest.get("manifest_version") != MANIFEST_VERSION or \
                manifest.get("schema_version") != known:
            return "unreadable"
        try:
            self.verify(artifact)
        except (ArtifactError, OSError):
            return "corrupt"
        for ref in artifact.manifest.get("inputs", []):
            if ref["stage"] == "file":
                continue
            label = str(ref["artifact_id"]).rsplit("-", 1)[0]
            current = self.list(ref["stage"], label)
            found = [a for a in current if a.id == ref["artifact_id"]]
            if not found or self.state(found[0], superseded=superseded) != "ok":
                return "stale"
            if superseded and ref["stage"] in SUPERSEDING_STAGES and current[-1].id != found[0].id:
                return "stale"
        return "ok"

    def require_fresh(self, artifact: Artifact) -> Artifact:
        """Refuse an artifact whose inputs are gone or were rebuilt, naming the stage to re-run.

        An artifact named by id or path is refused only when an input is gone or broken;
        one found as ``latest`` also when its input data has been rebuilt since.
        """
        if self.state(artifact, superseded=artifact.by_latest) == "stale":
            raise ArtifactError(
                f"artifact {artifact.stage}/{artifact.id} is stale: an input it was made from "
                f"has been rebuilt or removed; re-run `airground {artifact.stage}`.")
        return artifact


@dataclass(frozen=True)
class Leftover:
    """One entry of ``.tmp`` that no running command uses (see ``ArtifactStore.leftovers``)."""

    path: Path
    kind: str  # "unfinished", "old copy" or "checkpoint"
    bytes: int
    age_s: float


def _bytes(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def _lock_folder(path: Path) -> int | None:
    """Hold an ``flock`` on a folder (released when closed or when the process dies)."""
    if fcntl is None:  # pragma: no cover
        return None
    fd = os.open(path, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    return fd


def _in_use(path: Path) -> bool:
    """Whether a running writer holds the folder's lock."""
    if fcntl is None:  # pragma: no cover
        return False
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def _rerun_hint(artifact: Artifact) -> str:
    """How to remake an artifact: its stage, forced, on the inputs it was made from."""
    stage = artifact.manifest.get("stage", "?")
    inputs = [f"{r['stage']} {r['artifact_id']}" for r in artifact.manifest.get("inputs", [])
              if r.get("stage") != "file"]
    made_from = f" on the input it was made from ({', '.join(inputs)})" if inputs else ""
    return f"re-run `airground {stage} --force`{made_from}"


def _read_manifest(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads((path / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and "outputs" in data else None


def _safe_label(label: str) -> str:
    cleaned = "".join(c if c.isalnum() or c in "-_" else "_" for c in label.strip())
    return cleaned.upper() or "ARTIFACT"


@functools.cache
def package_versions() -> dict[str, str]:
    """Versions of Python and the packages results depend on."""
    versions = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


@functools.cache
def git_commit() -> str | None:
    """The commit of the airground checkout, when run from one."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent,
                             capture_output=True, text=True, timeout=5, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def trained_airports(art: Artifact | None) -> list[str]:
    """The airports a ``train`` artifact was trained on (ICAO labels).

    Its summary's ``airports``, else its graph inputs' labels, else its config's
    ``env.airports``; none when it says nothing (a hand-made policy) or for no artifact.
    """
    if art is None:
        return []
    found = list(art.summary.get("airports") or [])
    if not found:
        found = [i["artifact_id"].rsplit("-", 1)[0] for i in art.manifest.get("inputs", [])
                 if i.get("stage") == "annotate-segments"]
    if not found:
        env = art.config.get("env", {})
        found = list(env.get("airports") or []) if isinstance(env, dict) else []
    return [str(a).upper() for a in found]
