"""Field specifications of each message type, version SCHEMA_VERSION.

One table drives both the strict decoder (msgs/codec.py) and the JSON schema written into
bags (msgs/jsonschema.py). An array spec is ("array", dtype, shape): dtype is a numpy
little-endian type string, shape entries are fixed ints or a letter; the same letter must
have the same length everywhere in one message (e.g. every per-path array has P entries).
"""
from __future__ import annotations

SCHEMA_VERSION = 1
SCHEMA_NAME = "somv2v"

# ("time",) is an int >= 0 (nanoseconds); every ("int",) is signed 64-bit
HEADER = ("map", {"stamp_ns": ("time",), "seq": ("int",), "frame_id": ("str",), "pub_time_ns": ("time",)})
SOURCE = ("map", {"vehicle": ("str",), "stamp_ns": ("time",), "seq": ("int",), "pub_time_ns": ("time",)})
SOURCES = ("list", SOURCE, (2, 0))  # the Tx scan, then the Rx scan; or none (a producer that keeps no record)
TIMINGS = ("floatmap",)  # str -> float (ms), at most MAX_TIMINGS entries

FIELDS: dict[str, dict[str, tuple]] = {
    "LidarScan": {
        "header": HEADER,
        "vehicle": ("str",),
        "snapshot": ("int",),
        "pose": ("array", "<f8", (4,)),
        "velocity": ("array", "<f8", (3,)),
        "points": ("array", "<f4", ("N", 3)),
    },
    "ScattererMap": {
        "header": HEADER,
        "link": ("str",),
        "tx": ("str",),
        "rx": ("str",),
        "density": ("array", "<f4", ("S", "S")),
        "box": ("array", "<f8", (4,)),
        "features": ("array", "<f4", (3, "G", "G")),
        "n_valid": ("int",),
        "tx_pose": ("array", "<f8", (4,)),
        "rx_pose": ("array", "<f8", (4,)),
        "tx_velocity": ("array", "<f8", (3,)),
        "rx_velocity": ("array", "<f8", (3,)),
        "scatterers": ("array", "<f4", ("K", 3)),
        "scatterer_class": ("array", "|u1", ("K",)),
        "scatterer_cluster": ("array", "<i4", ("K",)),
        "sources": SOURCES,
        "timings_ms": TIMINGS,
    },
    "ChannelState": {
        "header": HEADER,
        "link": ("str",),
        "tx": ("str",),
        "rx": ("str",),
        "delay_s": ("array", "<f8", ("P",)),
        "gain": ("array", "<c8", ("P",)),
        "doppler_hz": ("array", "<f8", ("P",)),
        "kind": ("array", "|u1", ("P",)),
        "summary": ("map", {k: ("float",) for k in
                            ("distance_m", "k_factor_db", "rms_delay_spread_s", "doppler_spread_hz", "path_gain_db")}),
        "sources": SOURCES,
        "timings_ms": TIMINGS,
    },
}

# Largest array a decoder accepts, in elements (guards against a hostile shape field)
MAX_ARRAY_ELEMENTS = 1 << 26

# Bounds on the msgpack structure itself, enforced while unpacking, before any validation: a valid message
# nests three containers deep (message -> array map -> shape list), has at most 4 array items (a shape),
# about 30 containers and 20 map keys. The limits leave room and make a hostile payload cost at most
# MAX_CONTAINERS * MAX_MAP_LEN objects of work, whatever its size (see tests/test_bus_fuzz.py).
MAX_DEPTH = 6
MAX_CONTAINERS = 256
MAX_ARRAY_LEN = 8
MAX_MAP_LEN = 64
MAX_STR_LEN = 1024
MAX_TIMINGS = 32
INT64_MIN, INT64_MAX = -(1 << 63), (1 << 63) - 1
