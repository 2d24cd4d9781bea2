"""The exception tree: one base class, caught once by the CLI.

Every message names the bad value, what was expected, and the next action.
``exit_code`` is 2 for usage and configuration errors, 1 for everything else.
"""

from __future__ import annotations


class AirgroundError(Exception):
    """Base class of every error the CLI turns into a one-line message."""

    exit_code = 1


class ConfigError(AirgroundError):
    """A configuration file or override is invalid (unknown key, bad value)."""

    exit_code = 2


class UsageError(AirgroundError):
    """Arguments that cannot work together or name nothing."""

    exit_code = 2


class InputDataError(AirgroundError):
    """Input data (OSM file, pairs table, schedule) is malformed or unusable."""


class FetchError(AirgroundError):
    """Downloading from Overpass or reading a mirror failed."""


class ArtifactError(AirgroundError):
    """An artifact is missing, corrupt, stale or of an unknown schema."""


class GraphError(AirgroundError):
    """The graph cannot be built or does not fit the request."""


class RoutingError(AirgroundError):
    """An endpoint is unknown or a destination cannot be reached."""


class TrainingError(AirgroundError):
    """Training cannot start or continue (bad signature, no scenarios...)."""


class ValidationFailed(AirgroundError):
    """A validation threshold from the config was missed (CI gate)."""
