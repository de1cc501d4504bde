"""msgpack codec: message dataclass <-> bytes, with strict validation on decode.

Envelope: a msgpack map {"_schema": "somv2v", "_v": 1, "_type": name, <fields>}.
Arrays: a map {"dtype": "<f4", "shape": [N, 3], "data": bin} whose data is the raw
C-order little-endian buffer. The encoder hands msgpack a memoryview of the array (no
tobytes() copy); the decoder wraps msgpack's bin with np.frombuffer (no copy beyond
msgpack's own), so decoded arrays are read-only views.

Hostile input: the unpacker itself refuses long arrays/maps/strings, ext types, nesting
deeper than MAX_DEPTH and more than MAX_CONTAINERS containers (hooks raise as soon as
the limit is crossed, so the work is bounded whatever the payload's size), and every
error text shows values through reprlib (a few dozen characters, never the payload).
"""
from __future__ import annotations

import dataclasses
import math
import operator
import reprlib

import msgpack
import numpy as np

from .errors import MessageError
from .schema import (FIELDS, INT64_MAX, INT64_MIN, MAX_ARRAY_ELEMENTS, MAX_ARRAY_LEN, MAX_CONTAINERS, MAX_DEPTH,
                     MAX_MAP_LEN, MAX_STR_LEN, MAX_TIMINGS, SCHEMA_NAME, SCHEMA_VERSION)
from .types import MESSAGE_TYPES, Header, Source

_ENVELOPE = ("_schema", "_v", "_type")

# error texts show values through this: a hostile value (deeply nested, megabytes long) stays a few dozen characters
_repr = reprlib.Repr()
_repr.maxlevel, _repr.maxstring, _repr.maxother, _repr.maxlong = 2, 40, 40, 40
_repr.maxlist = _repr.maxtuple = _repr.maxdict = _repr.maxset = 4
MAX_ERROR_CHARS = 300


def short(value) -> str:
    try:
        return _repr.repr(value)
    except Exception:  # a repr that fails is not worth a crash
        return f"<{type(value).__name__}>"


def _as_int(value, where, minimum=INT64_MIN):
    """An int in [minimum, 2**63 - 1] (numpy ints accepted, bool and None refused), else MessageError."""
    if isinstance(value, bool):
        raise MessageError(f"{where}: expected an int, got a bool")
    try:
        value = operator.index(value)
    except TypeError:
        raise MessageError(f"{where}: expected an int, got {type(value).__name__} {short(value)}") from None
    if not minimum <= value <= INT64_MAX:
        raise MessageError(f"{where}: {short(value)} is outside [{minimum}, 2**63 - 1]")
    return value


# ---------------------------------------------------------------- encode
class _Fallback(Exception):
    """The fast encoder or decoder met something it does not take: the checked one says what (or takes it)."""


def _check_shape(shape, shape_spec, where: str, dims: dict) -> int:
    """An array's shape against its spec (fixed dims, named dims the same across the message's fields: ``dims``
    maps a name to (size, where it was met), and the element limit), checked on both sides: the checked decoder
    and the checked encoder. Without it on the sending side an (N, 4) cloud or a 4 x 4 pose was encoded and
    counted as sent, then dropped as malformed by every subscriber (a client probe, 21st session)."""
    shape = list(shape)
    _check(len(shape) == len(shape_spec), where, lambda: f"shape {shape} has {len(shape)} dims, expected {len(shape_spec)}")
    for i, (got, want) in enumerate(zip(shape, shape_spec)):
        if isinstance(want, int):
            _check(got == want, where, lambda: f"shape {shape}: dim {i} is {got}, expected {want}")
        else:
            prev = dims.setdefault(want, (got, where))
            _check(prev[0] == got, where, lambda: f"shape {shape}: {want}={got} but {prev[1]} has {want}={prev[0]}")
    n = math.prod(shape)
    _check(n <= MAX_ARRAY_ELEMENTS, where, lambda: f"{n} elements exceeds the limit {MAX_ARRAY_ELEMENTS}")
    return n


def _fast_shape(shape, want_shape, dims: dict) -> int:
    """``_check_shape`` for the fast encoder and decoder: the element count of a shape (a tuple or the wire's list)
    that meets its spec, else _Fallback (the checked code then words the error); ``dims`` maps a name to its size."""
    if len(shape) != len(want_shape):
        raise _Fallback
    n = 1
    for got, want in zip(shape, want_shape):
        if type(got) is not int or not 0 <= got <= INT64_MAX:
            raise _Fallback
        if type(want) is int:
            if got != want:
                raise _Fallback
        elif dims.setdefault(want, got) != got:
            raise _Fallback
        n *= got
    if n > MAX_ARRAY_ELEMENTS:
        raise _Fallback
    return n


def _encode_array(arr, dtype: str, where: str, shape_spec=None, dims=None):
    if arr is None:   # np.asarray(None) is a 0-d object array, which then failed in the cast
        raise MessageError(f"{where}: expected an array, got None")
    arr = np.asarray(arr)
    if shape_spec is not None:
        _check_shape(arr.shape, shape_spec, where, {} if dims is None else dims)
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


def _counts(allowed) -> str:
    """A list's allowed lengths as the spec says them: "exactly 2", "2 or 0"."""
    return f"exactly {allowed[0]}" if len(allowed) == 1 else " or ".join(map(str, allowed))


def _encode_value(value, spec, where, dims=None):
    """One field, checked; ``dims``: the named array dimensions (N, M) met so far in this message."""
    dims = {} if dims is None else dims
    kind = spec[0]
    if kind == "array":
        return _encode_array(value, spec[1], where, spec[2], dims)
    if kind == "map":
        if dataclasses.is_dataclass(value):
            # getattr, not dataclasses.asdict: asdict deep-copies every field (arrays included), which was
            # most of the encode time of a ChannelState (issue 13); the nested values are encoded below anyway
            return {k: _encode_value(getattr(value, k), s, f"{where}.{k}", dims) for k, s in spec[1].items()}
        return {k: _encode_value(value[k], s, f"{where}.{k}", dims) for k, s in spec[1].items()}
    if kind == "list":
        value = list(value)
        if len(value) not in spec[2]:
            raise MessageError(f"{where}: {len(value)} entries, the spec says {_counts(spec[2])}")
        return [_encode_value(v, spec[1], f"{where}[{i}]", dims) for i, v in enumerate(value)]
    if kind == "floatmap":
        if len(value) > MAX_TIMINGS:
            raise MessageError(f"{where}: {len(value)} entries, at most {MAX_TIMINGS}")
        return {_encode_value(k, ("str",), f"{where} key", dims): _encode_value(v, ("float",), f"{where}.{k}", dims)
                for k, v in value.items()}
    if kind == "int":
        return _as_int(value, where)
    if kind == "time":
        return _as_int(value, where, 0)
    if kind == "float":
        if isinstance(value, (str, bytes, bool)) or value is None:
            raise MessageError(f"{where}: expected a float, got {type(value).__name__} {short(value)}")
        try:
            return float(value)
        except (TypeError, ValueError):
            raise MessageError(f"{where}: expected a float, got {type(value).__name__} {short(value)}") from None
    if kind == "str":
        # str(None) would put "None" on the wire
        if not isinstance(value, str):
            raise MessageError(f"{where}: expected a string, got {type(value).__name__} {short(value)}")
        if len(value.encode()) > MAX_STR_LEN:
            raise MessageError(f"{where}: string of {len(value.encode())} bytes, at most {MAX_STR_LEN}")
        return str(value)
    raise AssertionError(kind)


_FLOAT_TYPES = (float, int, np.float64, np.float32)


def _fast_encode(value, spec, dims=None):
    """``_encode_value`` without the location text of every field (issue 13: most of a ChannelState's encode
    time). Takes the common case only (numpy arrays, a real one of another dtype cast as the checked encoder
    casts it; builtin or numpy float scalars, builtin ints, short strings) and raises _Fallback on anything
    else, for the checked encoder to take the whole message: the same wire map, or its error text."""
    dims = {} if dims is None else dims
    kind = spec[0]
    if kind == "array":
        if type(value) is not np.ndarray:
            raise _Fallback
        _fast_shape(value.shape, spec[2], dims)
        if value.dtype.str == spec[1] and value.flags.c_contiguous:
            return {"dtype": spec[1], "shape": list(value.shape), "data": memoryview(value).cast("B") if value.size
                    else b""}
        if value.dtype.kind == "c":   # refused or cast by the checked encoder, which words the error
            raise _Fallback
        return _encode_array(value, spec[1], "")
    if kind == "map":
        if type(value) is dict:
            return {k: _fast_encode(value[k], s, dims) for k, s in spec[1].items()}
        if not dataclasses.is_dataclass(value):
            raise _Fallback
        return {k: _fast_encode(getattr(value, k), s, dims) for k, s in spec[1].items()}
    if kind == "list":
        if type(value) is not list or len(value) not in spec[2]:
            raise _Fallback
        return [_fast_encode(v, spec[1], dims) for v in value]
    if kind == "floatmap":
        if type(value) is not dict or len(value) > MAX_TIMINGS:
            raise _Fallback
        out = {}
        for k, v in value.items():
            if type(k) is not str or not k.isascii() or len(k) > MAX_STR_LEN or type(v) not in _FLOAT_TYPES:
                raise _Fallback
            out[k] = float(v)
        return out
    if kind == "int" or kind == "time":
        if type(value) is not int or not (0 if kind == "time" else INT64_MIN) <= value <= INT64_MAX:
            raise _Fallback
        return value
    if kind == "float":
        if type(value) not in _FLOAT_TYPES:
            raise _Fallback
        return float(value)
    if kind == "str":
        # ASCII only: one byte a character in UTF-8, and no lone surrogate, which UTF-8 cannot encode (review)
        if type(value) is not str or not value.isascii() or len(value) > MAX_STR_LEN:
            raise _Fallback
        return value
    raise AssertionError(kind)


def to_wire(msg) -> dict:
    """The msgpack-ready map of a message (arrays as memoryviews)."""
    name = type(msg).__name__
    if name not in FIELDS:
        raise MessageError(f"cannot encode {name}: not a message type (known: {', '.join(FIELDS)})")
    out = {"_schema": SCHEMA_NAME, "_v": SCHEMA_VERSION, "_type": name}
    try:
        dims: dict = {}
        for key, spec in FIELDS[name].items():
            out[key] = _fast_encode(getattr(msg, key), spec, dims)
    except _Fallback:
        dims = {}
        for key, spec in FIELDS[name].items():
            out[key] = _encode_value(getattr(msg, key), spec, f"{name}.{key}", dims)
    return out


def encode(msg) -> bytes:
    """message -> bytes. Raises MessageError (never anything else) for a value the spec does not allow."""
    try:
        return msgpack.packb(to_wire(msg), use_bin_type=True)
    except MessageError:
        raise
    except (TypeError, ValueError, OverflowError, AttributeError, LookupError) as exc:   # IndexError: a numpy scalar
        raise MessageError(f"cannot encode {type(msg).__name__}: {type(exc).__name__}: {short(str(exc))}") from None


# ---------------------------------------------------------------- decode
def _check(cond, where, what):
    """what: a callable that builds the text, called only on failure (reprlib and f-strings cost on every field)."""
    if not cond:
        text = f"{where}: {what() if callable(what) else what}"
        raise MessageError(text if len(text) <= MAX_ERROR_CHARS else text[:MAX_ERROR_CHARS] + "...")


def _decode_array(value, dtype: str, shape_spec, where, dims: dict):
    _check(isinstance(value, dict), where, lambda: f"expected an array map, got {type(value).__name__}")
    _check(set(value) == {"dtype", "shape", "data"}, where,
           lambda: f"array map must have exactly dtype, shape, data (got {short(sorted(map(str, value)))})")
    _check(value["dtype"] == dtype, where, lambda: f"dtype {short(value['dtype'])}, expected {dtype!r}")
    shape = value["shape"]
    _check(isinstance(shape, list) and all(isinstance(d, int) and not isinstance(d, bool) and 0 <= d <= INT64_MAX
                                           for d in shape),
           where, lambda: f"shape must be a list of non-negative ints, got {short(shape)}")
    n = _check_shape(shape, shape_spec, where, dims)
    data = value["data"]
    _check(isinstance(data, (bytes, bytearray, memoryview)), where, lambda: f"data must be bin, got {type(data).__name__}")
    itemsize = np.dtype(dtype).itemsize
    _check(len(data) == n * itemsize, where, lambda: f"data has {len(data)} bytes, shape {shape} x {itemsize} needs {n * itemsize}")
    return np.frombuffer(data, dtype=dtype).reshape(shape)


def _decode_value(value, spec, where, dims):
    kind = spec[0]
    if kind == "array":
        return _decode_array(value, spec[1], spec[2], where, dims)
    if kind == "map":
        _check(isinstance(value, dict), where, lambda: f"expected a map, got {type(value).__name__}")
        _check(set(value) == set(spec[1]), where,
               lambda: f"keys {short(sorted(map(str, value)))}, expected {sorted(spec[1])}")
        return {k: _decode_value(value[k], s, f"{where}.{k}", dims) for k, s in spec[1].items()}
    if kind == "list":
        _check(isinstance(value, list), where, lambda: f"expected a list, got {type(value).__name__}")
        _check(len(value) in spec[2], where, lambda: f"{len(value)} entries, the spec says {_counts(spec[2])}")
        return [_decode_value(v, spec[1], f"{where}[{i}]", dims) for i, v in enumerate(value)]
    if kind == "floatmap":
        _check(isinstance(value, dict), where, lambda: f"expected a map, got {type(value).__name__}")
        _check(len(value) <= MAX_TIMINGS, where, lambda: f"{len(value)} entries, at most {MAX_TIMINGS}")
        for k, v in value.items():
            _check(isinstance(k, str), where, lambda: f"key {short(k)} is not a string")
            _check(isinstance(v, (int, float)) and not isinstance(v, bool), f"{where}.{k}",
                   lambda: f"not a number: {short(v)}")
        return {k: float(v) for k, v in value.items()}
    if kind in ("int", "time"):
        _check(isinstance(value, int) and not isinstance(value, bool), where, lambda: f"expected an int, got {short(value)}")
        lo = 0 if kind == "time" else INT64_MIN
        _check(lo <= value <= INT64_MAX, where, lambda: f"{short(value)} is outside [{lo}, 2**63 - 1]")
        return value
    if kind == "float":
        _check(isinstance(value, (int, float)) and not isinstance(value, bool), where,
               lambda: f"expected a float, got {short(value)}")
        return float(value)
    if kind == "str":
        _check(isinstance(value, str), where, lambda: f"expected a string, got {type(value).__name__}")
        return value
    raise AssertionError(kind)


_ITEMSIZE = {}   # dtype string -> itemsize


def _fast_value(value, spec, dims):
    """``_decode_value`` without building a location text or a message for every check (issue 13: those were
    half the decode time of a ScattererMap). Accepts a subset of what the checked decoder accepts (exact
    builtin types, as msgpack produces them) and raises _Fallback on anything else; the checked decoder then
    runs from the start, so every error text is its own."""
    kind = spec[0]
    if kind == "array":
        if type(value) is not dict or len(value) != 3:
            raise _Fallback
        try:
            dtype, shape, data = value["dtype"], value["shape"], value["data"]
        except KeyError:
            raise _Fallback from None
        if dtype != spec[1] or type(shape) is not list:
            raise _Fallback
        n = _fast_shape(shape, spec[2], dims)
        itemsize = _ITEMSIZE.get(dtype)
        if itemsize is None:
            itemsize = _ITEMSIZE[dtype] = np.dtype(dtype).itemsize
        if type(data) not in (bytes, bytearray, memoryview) or len(data) != n * itemsize:
            raise _Fallback
        return np.frombuffer(data, dtype=dtype).reshape(shape)
    if kind == "map":
        fields = spec[1]
        if type(value) is not dict or len(value) != len(fields):
            raise _Fallback
        try:
            return {k: _fast_value(value[k], s, dims) for k, s in fields.items()}
        except KeyError:
            raise _Fallback from None
    if kind == "list":
        if type(value) is not list or len(value) not in spec[2]:
            raise _Fallback
        return [_fast_value(v, spec[1], dims) for v in value]
    if kind == "floatmap":
        if type(value) is not dict or len(value) > MAX_TIMINGS:
            raise _Fallback
        out = {}
        for k, v in value.items():
            t = type(v)
            if type(k) is not str or (t is not float and t is not int):
                raise _Fallback
            out[k] = float(v)
        return out
    if kind == "int" or kind == "time":
        if type(value) is not int or not (0 if kind == "time" else INT64_MIN) <= value <= INT64_MAX:
            raise _Fallback
        return value
    if kind == "float":
        t = type(value)
        if t is float:
            return value
        if t is int:
            return float(value)
        raise _Fallback
    if kind == "str":
        if type(value) is not str:
            raise _Fallback
        return value
    raise AssertionError(kind)


def from_wire(obj, expected_type: str | None = None):
    """Validate a decoded msgpack map and build the message dataclass."""
    _check(isinstance(obj, dict), "message", lambda: f"top level must be a map, got {type(obj).__name__}")
    _check(obj.get("_schema") == SCHEMA_NAME, "message",
           lambda: f"_schema is {short(obj.get('_schema'))}, expected {SCHEMA_NAME!r}")
    version = obj.get("_v")
    # an int, not a value equal to one: True and 1.0 passed `== 1` (a client probe, 22nd session)
    _check(type(version) is int and version == SCHEMA_VERSION, "message",
           lambda: f"schema version {short(version)}, this decoder reads version {SCHEMA_VERSION}")
    name = obj.get("_type")
    _check(isinstance(name, str) and name in FIELDS, "message",
           lambda: f"unknown _type {short(name)} (known: {', '.join(FIELDS)})")
    if expected_type is not None:
        _check(name == expected_type, "message", lambda: f"got a {name}, expected a {expected_type}")
    spec = FIELDS[name]
    keys = set(obj) - set(_ENVELOPE)
    missing, extra = set(spec) - keys, keys - set(spec)
    _check(not missing, name, lambda: f"missing field(s) {sorted(missing)}")
    _check(not extra, name, lambda: f"unknown field(s) {short(sorted(map(str, extra)))}")
    try:
        values = _fast_fields(obj, spec)
    except _Fallback:   # the checked decoder: its error text, or the value where the fast one was too strict
        dims: dict = {}
        values = {k: _decode_value(obj[k], s, f"{name}.{k}", dims) for k, s in spec.items()}
    values["header"] = Header(**values["header"])
    if "sources" in values:
        values["sources"] = [Source(**s) for s in values["sources"]]
    return MESSAGE_TYPES[name](**values)


def _fast_fields(obj, spec) -> dict:
    dims: dict = {}
    return {k: _fast_value(obj[k], s, dims) for k, s in spec.items()}


class _Limits:
    """msgpack hooks that bound nesting depth and container count while unpacking.

    msgpack builds innermost containers first and calls the hook on each; the depth of a
    container is 1 + the deepest container inside it. Raising from a hook stops the
    unpacker at once, so a hostile payload costs at most MAX_CONTAINERS hooks."""

    def __init__(self):
        self.count = 0
        self.depth: dict[int, int] = {}  # id(container) -> depth; the containers stay alive until unpack ends

    def _seen(self, obj, children):
        self.count += 1
        if self.count > MAX_CONTAINERS:
            raise MessageError(f"message: more than {MAX_CONTAINERS} maps/arrays")
        depth, d = self.depth, 1
        for c in children:
            t = type(c)
            if t is list or t is dict:
                dc = depth[id(c)] + 1
                if dc > d:
                    d = dc
        if d > MAX_DEPTH:
            raise MessageError(f"message: nested deeper than {MAX_DEPTH} levels")
        depth[id(obj)] = d
        return obj

    def list_hook(self, obj):
        return self._seen(obj, obj)

    def object_hook(self, obj):
        return self._seen(obj, obj.values())


def unpack(data):
    """bytes -> plain msgpack objects under the structural limits; MessageError on anything wrong."""
    limits = _Limits()
    try:
        return msgpack.unpackb(data, raw=False, strict_map_key=True, max_array_len=MAX_ARRAY_LEN,
                               max_map_len=MAX_MAP_LEN, max_str_len=MAX_STR_LEN, max_ext_len=0,
                               list_hook=limits.list_hook, object_hook=limits.object_hook)
    except MessageError:
        raise
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise MessageError(f"message: not valid msgpack ({type(exc).__name__}: {short(str(exc))})") from None


def decode(data, expected_type: str | None = None):
    """bytes -> message. Raises MessageError (never anything else) on bad input."""
    obj = unpack(data)
    try:
        return from_wire(obj, expected_type)
    except MessageError:
        raise
    except Exception as exc:  # a validator bug or an input nobody foresaw: still just a bad message
        raise MessageError(f"message: {type(exc).__name__}: {short(str(exc))}") from None


def message_type(data) -> str | None:
    """Peek the _type of encoded bytes without full validation (for tools); None if unreadable."""
    try:
        obj = unpack(data)
        return obj.get("_type") if isinstance(obj, dict) else None
    except Exception:
        return None
