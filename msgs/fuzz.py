"""Hostile payloads for the bus fuzz (tests/test_bus_fuzz.py, benchmarks/bus_fuzz.py).

corpus(n, seed) yields (kind, frames, valid): the frames of one ZeroMQ message and whether a
correct decoder must accept it. Kinds: valid messages, bit flips and truncations of valid
ones, nesting (deep and wide), huge payloads (up to HUGE_BYTES), out-of-range integers,
type confusion, random bytes and wrong frame counts. Deterministic for a seed.
"""
from __future__ import annotations

import random

import msgpack

from . import encode, examples

HUGE_BYTES = 24 << 20
TOPIC = b"/links/A-B/channel"


def _valid(rng):
    return examples.channel_state("A-B", seq=rng.randrange(1 << 20), n_paths=rng.randrange(0, 40))


def _wire(rng):
    return msgpack.unpackb(encode(_valid(rng)), raw=False)


def _nest(depth, leaf=0, as_map=False):
    v = leaf
    for _ in range(depth):
        v = {"k": v} if as_map else [v]
    return v


_FIELDS = ["header", "link", "tx", "rx", "delay_s", "gain", "doppler_hz", "kind", "summary", "sources", "timings_ms"]


def _put(rng, w, value):
    """Replace a random field, sub-field or array part of w with value."""
    key = rng.choice(_FIELDS)
    target = w[key]
    if isinstance(target, dict) and target and rng.random() < 0.6:
        sub = rng.choice(list(target))
        target[sub] = value
    elif isinstance(target, list) and target and rng.random() < 0.6:
        target[rng.randrange(len(target))] = value
    else:
        w[key] = value
    return w


def _pack(obj):
    return msgpack.packb(obj, use_bin_type=True)


def _nested(rng):
    depth = rng.choice([7, 10, 100, 500, 1000, 1020])
    return _pack(_put(rng, _wire(rng), _nest(depth, as_map=rng.random() < 0.3)))


def _wide(rng):
    # many small containers: as much work per byte as msgpack allows
    fan = rng.choice([4, 8, 16])
    value = None
    for _ in range(rng.choice([2, 3, 4, 5])):
        value = [value] * fan
    return _pack(_put(rng, _wire(rng), value))


def _huge(rng):
    size = rng.choice([1 << 20, 8 << 20, HUGE_BYTES])
    choice = rng.randrange(6)
    if choice == 0:  # array32 header of nils
        return b"\xdd" + (size).to_bytes(4, "big") + b"\xc0" * size
    if choice == 1:  # map32 header claiming far more than present
        return b"\xdf" + (size).to_bytes(4, "big") + b"\xa1k\xc0" * 1000
    if choice == 2:  # a huge str in a str field
        return _pack(_put(rng, _wire(rng), "x" * size))
    if choice == 3:  # array data that does not match its shape
        w = _wire(rng)
        w["delay_s"] = {"dtype": "<f8", "shape": [3], "data": b"\0" * size}
        return _pack(w)
    if choice == 4:  # a shape claiming 2**62 elements
        w = _wire(rng)
        w["delay_s"] = {"dtype": "<f8", "shape": [1 << 62], "data": b"\0" * 8}
        return _pack(w)
    w = _wire(rng)  # many sources
    w["sources"] = w["sources"] * (size // 200)
    return _pack(w)


_OUT_OF_RANGE = [1 << 63, (1 << 64) - 1, -(1 << 63), -1, 2.5, float("nan"), True, None, "7", b"7", [], {}]


def _out_of_range(rng):
    w = _wire(rng)
    v = rng.choice(_OUT_OF_RANGE)
    where = rng.randrange(4)
    valid = False
    if where < 2:
        field = rng.choice(["stamp_ns", "seq", "pub_time_ns"])
        (w["header"] if where == 0 else w["sources"][rng.randrange(2)])[field] = v
        lo = -(1 << 63) if field == "seq" else 0  # times are >= 0, seq is any int64
        valid = isinstance(v, int) and not isinstance(v, bool) and lo <= v < (1 << 63)
    elif where == 2:
        w["summary"][rng.choice(list(w["summary"]))] = "x" if isinstance(v, (int, float)) else v
    else:
        w["delay_s"]["shape"] = [v]
    return _pack(w), valid


def _confused(rng):
    w = _wire(rng)
    key = rng.choice(list(w))
    value = rng.choice([0, "s", b"b", [1, 2], {"a": 1}, None, 1.5, {"dtype": "<f8", "shape": [1], "data": b"x"}])
    w[key] = value
    # a string where a string belongs, or a str -> number map as timings, is fine
    return _pack(w), (key in ("link", "tx", "rx") and value == "s") or (key == "timings_ms" and value == {"a": 1})


def _flip(rng):
    data = bytearray(encode(_valid(rng)))
    for _ in range(rng.randrange(1, 8)):
        i = rng.randrange(len(data))
        data[i] ^= 1 << rng.randrange(8)
    return bytes(data)


def _truncated(rng):
    data = encode(_valid(rng))
    return data[:rng.randrange(len(data))]


def corpus(n: int = 10000, seed: int = 0, huge_every: int = 500):
    """Yield (kind, frames, valid) n times."""
    rng = random.Random(seed)
    for i in range(n):
        if huge_every and i % huge_every == huge_every - 1:
            yield "huge", [TOPIC, _huge(rng)], False
            continue
        r = rng.random()
        if r < 0.15:
            yield "valid", [TOPIC, encode(_valid(rng))], True
        elif r < 0.30:
            yield "nested", [TOPIC, _nested(rng)], False
        elif r < 0.40:
            yield "wide", [TOPIC, _wide(rng)], False
        elif r < 0.55:
            payload, valid = _out_of_range(rng)
            yield "out_of_range", [TOPIC, payload], valid
        elif r < 0.65:
            payload, valid = _confused(rng)
            yield "confused", [TOPIC, payload], valid
        elif r < 0.80:
            yield "bitflip", [TOPIC, _flip(rng)], None  # a flip may land in array data: either answer is right
        elif r < 0.90:
            yield "truncated", [TOPIC, _truncated(rng)], False
        elif r < 0.97:
            yield "random", [TOPIC, rng.randbytes(rng.randrange(0, 4096))], False
        else:
            yield "frames", [TOPIC] + [b"x"] * rng.choice([0, 2, 3]), False
