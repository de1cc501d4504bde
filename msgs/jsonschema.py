"""JSON Schema of each message type, generated from msgs/schema.py.

Written into MCAP Schema records (encoding "jsonschema") so that standard MCAP tools
show what a channel holds. It describes the decoded msgpack structure; array "data"
is msgpack bin (bytes), which JSON Schema can only call a string with a media type.
"""
from __future__ import annotations

import json

from .schema import FIELDS, INT64_MAX, INT64_MIN, MAX_TIMINGS, SCHEMA_NAME, SCHEMA_VERSION


def _node(spec) -> dict:
    kind = spec[0]
    if kind == "array":
        shape = ["any" if not isinstance(d, int) else d for d in spec[2]]
        return {"type": "object", "description": f"ndarray dtype {spec[1]} shape {list(spec[2])}",
                "required": ["dtype", "shape", "data"], "additionalProperties": False,
                "properties": {"dtype": {"const": spec[1]},
                               # each fixed dimension pinned, every one >= 0 (a pose of [5] was valid here: a review)
                               "shape": {"type": "array", "minItems": len(shape), "maxItems": len(shape),
                                         "prefixItems": [{"type": "integer", "minimum": 0} if d == "any" else
                                                         {"const": d} for d in shape],
                                         "items": False},
                               "data": {"type": "string", "contentMediaType": "application/octet-stream",
                                        "description": "msgpack bin: raw C-order little-endian buffer"}}}
    if kind == "map":
        return {"type": "object", "required": list(spec[1]), "additionalProperties": False,
                "properties": {k: _node(s) for k, s in spec[1].items()}}
    if kind == "list":
        return {"type": "array", "items": _node(spec[1]),
                "anyOf": [{"minItems": n, "maxItems": n} for n in spec[2]]}
    if kind == "floatmap":
        return {"type": "object", "additionalProperties": {"type": "number"}, "maxProperties": MAX_TIMINGS}
    return {"int": {"type": "integer", "minimum": INT64_MIN, "maximum": INT64_MAX},
            "time": {"type": "integer", "minimum": 0, "maximum": INT64_MAX},
            "float": {"type": "number"}, "str": {"type": "string"}}[kind]


def schema_name(type_name: str) -> str:
    return f"{SCHEMA_NAME}/{type_name}"


def json_schema(type_name: str) -> dict:
    props = {"_schema": {"const": SCHEMA_NAME}, "_v": {"const": SCHEMA_VERSION}, "_type": {"const": type_name}}
    props.update({k: _node(s) for k, s in FIELDS[type_name].items()})
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": schema_name(type_name),
            "type": "object", "required": list(props), "additionalProperties": False, "properties": props}


def json_schema_bytes(type_name: str) -> bytes:
    return json.dumps(json_schema(type_name), separators=(",", ":")).encode()
