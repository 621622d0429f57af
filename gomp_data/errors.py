"""Errors the pipeline records per object instead of crashing a build."""


class GompDataError(Exception):
    """Base of every expected, per-object failure; its message names the problem."""


class SourceError(GompDataError):
    """An object could not be obtained: unknown id, unreachable mirror, bad archive."""


class ObjectUnavailable(SourceError):
    """The catalogue lists the object but this server or mirror does not have it (404, no file):
    reported as unavailable, not as a failed object."""


class MeshError(GompDataError):
    """A mesh is unusable: empty, unparsable, non-finite, flat, not repairable."""


class Rejected(GompDataError):
    """The object was processed correctly but a stage has nothing to give for it (no graspable
    resting pose, say): reported with its reason, not counted as a failed build."""


class ConfigError(GompDataError):
    """A usage or configuration problem; the CLI exits 2 for it."""
