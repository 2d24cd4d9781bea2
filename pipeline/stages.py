"""The stage records: one name, version and schema version per stage, imported by its readers.

A stage's ``version`` enters every artifact's fingerprint (bump it when the stage
computes something different from the same inputs); its ``schema_version`` is the
layout of the files it writes (readers refuse another one). Readers name the record
(``store.resolve(stages.TRAIN, ref)``), never a literal.

>>> TRAIN.name, ANNOTATE_SEGMENTS.schema_version
('train', 1)
>>> [s.name for s in SUPERSEDING]
['fetch-osm', 'build-graph', 'annotate-segments']
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Stage:
    """One stage of the pipeline: what its artifacts are called and versioned as."""

    name: str
    version: int = 1
    schema_version: int = 1

    @property
    def command(self) -> str:
        """The CLI command that writes it (``airground <command>``)."""
        return self.name


FETCH_OSM = Stage("fetch-osm")
BUILD_GRAPH = Stage("build-graph")
ANNOTATE_SEGMENTS = Stage("annotate-segments")  # "the graph"
# version 2 (2026-12-15): segment speed limits and the runway rules in the cost model, the
# episode clock; the same config and inputs now compute something else
TRAIN = Stage("train", version=2)  # train and train-multi: a policy
VALIDATE = Stage("validate", version=2)
SIMULATE = Stage("simulate", version=2)
REPORT = Stage("report", version=2)  # 2: interactive maps
MATCH = Stage("match", version=2)  # real tracks on a graph; v2: ground track, dead-reckoned ends

ALL = (FETCH_OSM, BUILD_GRAPH, ANNOTATE_SEGMENTS, TRAIN, VALIDATE, SIMULATE, REPORT, MATCH)
# Stages that derive data from data: a newer artifact of the same label supersedes the
# older one (the OSM file or a build option changed). Experiment stages (train, validate,
# simulate, report) keep several artifacts per label side by side.
SUPERSEDING = (FETCH_OSM, BUILD_GRAPH, ANNOTATE_SEGMENTS)
