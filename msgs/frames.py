"""Coordinate frames a message's geometry may be in (``header.frame_id``; spec: msgs/README.md, "Frames").

``"world"``: right-handed, x east, y north, z up. ``"world_yaw/<degrees>"``: the world frame turned about
its z axis through the origin by that yaw (a decimal number of degrees, e.g. ``world_yaw/37.125``); a
point p given in it is at Rz(yaw) p in the world, a yaw given in it is yaw + that yaw in the world. scar
puts a link's map in such a frame when the streets do not run along the world axes (the grid then runs
along the streets, as in ScaR's training): box, density, features, poses, velocities and scatterers of that
ScattererMap are all in that one frame, so the channel model needs no conversion (the channel is the same
in any frame) and only a consumer that draws or compares positions in the world converts.
"""
from __future__ import annotations

import math
import re

import numpy as np

WORLD = "world"
_PREFIX = "world_yaw/"
_DEGREES = re.compile(r"-?[0-9]+(\.[0-9]+)?")   # a plain decimal (float() would also take "1_0", " 37", "1e2")


def rotated_frame_id(yaw_deg: float) -> str:
    """The frame id of the world turned by ``yaw_deg`` (``"world"`` for 0). The text holds the yaw to
    0.001 degree: producers turn by exactly the parsed value (``frame_yaw_deg``), so every reader agrees."""
    if yaw_deg == 0.0:
        return WORLD
    return f"{_PREFIX}{yaw_deg:.3f}"


def frame_yaw_deg(frame_id: str) -> float | None:
    """The yaw (degrees) of ``frame_id`` against the world: 0.0 for ``"world"``, None for a frame id this
    reader does not know (a sensor's own frame, or a malformed one)."""
    if frame_id == WORLD:
        return 0.0
    if not isinstance(frame_id, str) or not frame_id.startswith(_PREFIX):
        return None
    text = frame_id[len(_PREFIX):]
    if not _DEGREES.fullmatch(text):
        return None
    yaw = float(text)
    return yaw if abs(yaw) <= 360.0 else None


def turn_xy(x, y, yaw_deg: float):
    """(x, y) turned by ``yaw_deg`` about the origin (counter-clockwise): coordinates in a frame turned by
    ``yaw_deg`` -> the world; with -yaw_deg, world -> that frame. The one formula every converter uses."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return c * x - s * y, s * x + c * y


def to_world_xy(xy, yaw_deg: float) -> np.ndarray:
    """Points [..., 2 or 3] of a frame turned by ``yaw_deg`` -> world (z unchanged)."""
    p = np.array(xy, np.float64)
    if yaw_deg == 0.0:
        return p
    p[..., 0], p[..., 1] = turn_xy(p[..., 0].copy(), p[..., 1].copy(), yaw_deg)
    return p


def from_world_xy(xy, yaw_deg: float) -> np.ndarray:
    """World points [..., 2 or 3] -> the frame turned by ``yaw_deg`` (z unchanged)."""
    return to_world_xy(xy, -yaw_deg) if yaw_deg != 0.0 else np.array(xy, np.float64)
