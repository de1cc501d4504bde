"""Errors a user can act on. Commands catch ``SomError`` and print its message instead of a traceback."""


class SomError(Exception):
    """Base class: a bad file, parameter or model. The message says what is wrong and where."""


class ScenarioError(SomError, ValueError):
    """A scenario file is malformed: the message names the file and the field."""


class DatasetError(SomError):
    """A dataset directory is missing, incomplete or inconsistent."""


class EmptySplitError(DatasetError):
    """A dataset (or one scene of it) has no shards in the asked split: a multi-scene reader skips
    that scene; a damaged shard is a plain DatasetError and is never skipped."""


class ModelError(SomError):
    """A model file is missing or does not fit (for example, a wrong input shape)."""
