"""msgpack codec: message dataclass <-> bytes, with strict validation on decode.

Envelope: a msgpack map {"_schema": "somv2v", "_v": 1, "_type": name, <fields>}.
Arrays: a map {"dtype": "<f4", "shape": [N, 3], "data": bin} whose data is the raw
C-order little-endian buffer. The encoder hands msgpack a memoryview of the array (no
tobytes() copy); the decoder wraps msgpack's bin with np.frombuffer (no copy beyond
msgpack's own), so decoded arrays are read-only views.
"""
from __future__ import annotations

import dataclasses
import math

import msgpack
import numpy as np

from .errors import MessageError
from .schema import FIELDS, MAX_ARRAY_ELEMENTS, SCHEMA_NAME, SCHEMA_VERSION
from .types import MESSAGE_TYPES, Header, Source

_ENVELOPE = ("_schema", "_v", "_type")


# ---------------------------------------------------------------- encode
def _encode_array(arr, dtype: str, where: str):
    arr = np.asarray(arr)
    want = np.dtype(dtype)
    if arr.dtype != want:
        # a cast is a copy, but only when the producer handed the wrong dtype
        if arr.dtype.kind == "c" and want.kind != "c":
            raise MessageError(f"{where}: complex array given for a real {dtype} field")
        arr = arr.astype(want)
    if not arr.flags.c_contiguous:
        arr = np.ascontiguousarray(arr)
    data = memoryview(arr).cast("B") if arr.size else b""
    return {"dtype": dtype, "shape": list(arr.shape), "data": data}


def _encode_value(value, spec, where):
    kind = spec[0]
    if kind == "array":
        return _encode_array(value, spec[1], where)
    if kind == "map":
        if dataclasses.is_dataclass(value):
            value = dataclasses.asdict(value)
        return {k: _encode_value(value[k], s, f"{where}.{k}") for k, s in spec[1].items()}
    if kind == "list":
        return [_encode_value(v, spec[1], f"{where}[{i}]") for i, v in enumerate(value)]
    if kind == "floatmap":
        return {str(k): float(v) for k, v in value.items()}
    if kind == "int":
        return int(value)
    if kind == "float":
        return float(value)
    if kind == "str":
        return str(value)
    raise AssertionError(kind)


def to_wire(msg) -> dict:
    """The msgpack-ready map of a message (arrays as memoryviews)."""
    name = type(msg).__name__
    if name not in FIELDS:
        raise MessageError(f"cannot encode {name}: not a message type (known: {', '.join(FIELDS)})")
    out = {"_schema": SCHEMA_NAME, "_v": SCHEMA_VERSION, "_type": name}
    for key, spec in FIELDS[name].items():
        out[key] = _encode_value(getattr(msg, key), spec, f"{name}.{key}")
    return out


def encode(msg) -> bytes:
    return msgpack.packb(to_wire(msg), use_bin_type=True)


# ---------------------------------------------------------------- decode
def _check(cond, where, what):
    if not cond:
        raise MessageError(f"{where}: {what}")


def _decode_array(value, dtype: str, shape_spec, where, dims: dict):
    _check(isinstance(value, dict), where, f"expected an array map, got {type(value).__name__}")
    _check(set(value) == {"dtype", "shape", "data"}, where,
           f"array map must have exactly dtype, shape, data (got {sorted(map(str, value))})")
    _check(value["dtype"] == dtype, where, f"dtype {value['dtype']!r}, expected {dtype!r}")
    shape = value["shape"]
    _check(isinstance(shape, list) and all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape),
           where, f"shape must be a list of non-negative ints, got {shape!r}")
    _check(len(shape) == len(shape_spec), where, f"shape {shape} has {len(shape)} dims, expected {len(shape_spec)}")
    for i, (got, want) in enumerate(zip(shape, shape_spec)):
        if isinstance(want, int):
            _check(got == want, where, f"shape {shape}: dim {i} is {got}, expected {want}")
        else:
            prev = dims.setdefault(want, (got, where))
            _check(prev[0] == got, where, f"shape {shape}: {want}={got} but {prev[1]} has {want}={prev[0]}")
    n = math.prod(shape)
    _check(n <= MAX_ARRAY_ELEMENTS, where, f"{n} elements exceeds the limit {MAX_ARRAY_ELEMENTS}")
    data = value["data"]
    _check(isinstance(data, (bytes, bytearray, memoryview)), where, f"data must be bin, got {type(data).__name__}")
    itemsize = np.dtype(dtype).itemsize
    _check(len(data) == n * itemsize, where, f"data has {len(data)} bytes, shape {shape} x {itemsize} needs {n * itemsize}")
    return np.frombuffer(data, dtype=dtype).reshape(shape)


def _decode_value(value, spec, where, dims):
    kind = spec[0]
    if kind == "array":
        return _decode_array(value, spec[1], spec[2], where, dims)
    if kind == "map":
        _check(isinstance(value, dict), where, f"expected a map, got {type(value).__name__}")
        _check(set(value) == set(spec[1]), where,
               f"keys {sorted(map(str, value))}, expected {sorted(spec[1])}")
        return {k: _decode_value(value[k], s, f"{where}.{k}", dims) for k, s in spec[1].items()}
    if kind == "list":
        _check(isinstance(value, list), where, f"expected a list, got {type(value).__name__}")
        return [_decode_value(v, spec[1], f"{where}[{i}]", dims) for i, v in enumerate(value)]
    if kind == "floatmap":
        _check(isinstance(value, dict), where, f"expected a map, got {type(value).__name__}")
        for k, v in value.items():
            _check(isinstance(k, str), where, f"key {k!r} is not a string")
            _check(isinstance(v, (int, float)) and not isinstance(v, bool), f"{where}.{k}", f"not a number: {v!r}")
        return {k: float(v) for k, v in value.items()}
    if kind == "int":
        _check(isinstance(value, int) and not isinstance(value, bool), where, f"expected an int, got {value!r}")
        return value
    if kind == "float":
        _check(isinstance(value, (int, float)) and not isinstance(value, bool), where, f"expected a float, got {value!r}")
        return float(value)
    if kind == "str":
        _check(isinstance(value, str), where, f"expected a string, got {type(value).__name__}")
        return value
    raise AssertionError(kind)


def from_wire(obj, expected_type: str | None = None):
    """Validate a decoded msgpack map and build the message dataclass."""
    _check(isinstance(obj, dict), "message", f"top level must be a map, got {type(obj).__name__}")
    _check(obj.get("_schema") == SCHEMA_NAME, "message", f"_schema is {obj.get('_schema')!r}, expected {SCHEMA_NAME!r}")
    version = obj.get("_v")
    _check(version == SCHEMA_VERSION, "message",
           f"schema version {version!r}, this decoder reads version {SCHEMA_VERSION}")
    name = obj.get("_type")
    _check(name in FIELDS, "message", f"unknown _type {name!r} (known: {', '.join(FIELDS)})")
    if expected_type is not None:
        _check(name == expected_type, "message", f"got a {name}, expected a {expected_type}")
    spec = FIELDS[name]
    keys = set(obj) - set(_ENVELOPE)
    missing, extra = set(spec) - keys, keys - set(spec)
    _check(not missing, name, f"missing field(s) {sorted(missing)}")
    _check(not extra, name, f"unknown field(s) {sorted(map(str, extra))}")
    dims: dict = {}
    values = {k: _decode_value(obj[k], s, f"{name}.{k}", dims) for k, s in spec.items()}
    values["header"] = Header(**values["header"])
    if "sources" in values:
        values["sources"] = [Source(**s) for s in values["sources"]]
    return MESSAGE_TYPES[name](**values)


def decode(data, expected_type: str | None = None):
    """bytes -> message. Raises MessageError (never anything else) on bad input."""
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except MessageError:
        raise
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise MessageError(f"message: not valid msgpack ({type(exc).__name__}: {exc})") from None
    return from_wire(obj, expected_type)


def message_type(data) -> str | None:
    """Peek the _type of encoded bytes without full validation (for tools); None if unreadable."""
    try:
        obj = msgpack.unpackb(data, raw=False)
        return obj.get("_type") if isinstance(obj, dict) else None
    except Exception:
        return None
