"""Errors of the channel model. All are ``somv2v.errors.SomError`` subclasses, so the CLI prints
their message instead of a traceback."""
from __future__ import annotations

from somv2v.errors import DatasetError, SomError


class ChannelInputError(SomError, ValueError):
    """An input of the channel model (density map, box, feature maps, positions) is malformed."""


class ChannelParamsError(SomError, ValueError):
    """A channel parameter file is missing a field or holds an impossible value."""


class ChannelDatasetError(DatasetError):
    """The ray-traced dataset needed by ``channel fit`` / ``channel validate`` is missing or inconsistent."""
