"""The wire contract of somv2v: message types and their msgpack codec (spec: msgs/README.md)."""
from .codec import decode, encode, from_wire, message_type, to_wire
from .errors import MessageError
from .schema import SCHEMA_VERSION
from .types import (PATH_DYNAMIC, PATH_GROUND, PATH_KIND_NAMES, PATH_LOS, PATH_STATIC, SCAT_DYNAMIC, SCAT_STATIC,
                    SCAT_UNKNOWN, SUMMARY_KEYS, ChannelState, Header, LidarScan, ScattererMap, Source)

__all__ = [
    "encode", "decode", "to_wire", "from_wire", "message_type", "MessageError", "SCHEMA_VERSION",
    "Header", "Source", "LidarScan", "ScattererMap", "ChannelState", "SUMMARY_KEYS", "PATH_KIND_NAMES",
    "PATH_LOS", "PATH_GROUND", "PATH_STATIC", "PATH_DYNAMIC", "SCAT_STATIC", "SCAT_DYNAMIC", "SCAT_UNKNOWN",
]
