"""The wire contract under hostile input (issue 15, items 2 and 8): bounded unpack, short errors, int64 both ways."""
import time
import tracemalloc

import msgpack
import numpy as np
import pytest

import msgs
from msgs import examples
from msgs import schema

MAX_TIMINGS = getattr(schema, "MAX_TIMINGS", 32)  # the old code had no cap: the test names one


def _wire(m):
    return msgpack.unpackb(msgs.encode(m), raw=False)


def _reject(obj_or_bytes, match=None):
    data = obj_or_bytes if isinstance(obj_or_bytes, bytes) else msgpack.packb(obj_or_bytes, use_bin_type=True)
    tracemalloc.start()
    try:
        with pytest.raises(msgs.MessageError, match=match) as exc:
            msgs.decode(data)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return str(exc.value), peak


def test_a_deeply_nested_int_field_is_a_short_message_error():
    w = _wire(examples.lidar_scan(n_points=10))
    nested = 0
    for _ in range(1000):
        nested = [nested]
    w["snapshot"] = nested  # 1.7 KB: RecursionError inside the error text before the fix
    text, _ = _reject(w, "nested deeper")
    assert len(text) < 300


def test_a_32_mib_array_of_nils_is_refused_without_building_it():
    payload = b"\xdd" + (32 << 20).to_bytes(4, "big") + b"\xc0" * (32 << 20)
    text, peak = _reject(payload, "max_array_len")
    assert len(text) < 300 and peak < 1 << 20  # was +608 MiB and a 192 MiB error text


def test_many_small_containers_are_cut_off_early():
    w = _wire(examples.lidar_scan(n_points=10))
    w["vehicle"] = [[[[None] * 8] * 8] * 8] * 8  # 585 small lists, 4 levels
    text, peak = _reject(w, "maps/arrays|nested")
    assert peak < 1 << 20


def test_sources_must_be_two_or_none():
    w = _wire(examples.channel_state())
    w["sources"] = w["sources"] * 2
    _reject(w, "sources.*4 entries, the spec says 2 or 0")
    w["sources"] = w["sources"][:1]
    _reject(w, "2 or 0")
    c = examples.channel_state()
    c.sources = c.sources[:1]
    with pytest.raises(msgs.MessageError, match="2 or 0"):
        msgs.encode(c)
    c.sources = []   # a producer that keeps no record (msgs/README.md)
    assert msgs.decode(msgs.encode(c)).sources == []


def test_sixty_mib_of_sources_is_refused_at_once():
    src = {"vehicle": "Car1", "stamp_ns": 1, "seq": 1, "pub_time_ns": 1}
    w = _wire(examples.channel_state())
    w["sources"] = [src] * (60 << 20 // 40)
    data = msgpack.packb(w, use_bin_type=True)
    t0 = time.perf_counter()
    _reject(data, "max_array_len")
    assert time.perf_counter() - t0 < 1.0  # was 11 s; this bound is loose on purpose (shared CPUs)


def test_timings_are_capped():
    w = _wire(examples.channel_state())
    w["timings_ms"] = {f"stage{i}": 1.0 for i in range(MAX_TIMINGS + 1)}
    _reject(w, "at most")
    c = examples.channel_state()
    c.timings_ms = {f"stage{i}": 1.0 for i in range(MAX_TIMINGS + 1)}
    with pytest.raises(msgs.MessageError, match="at most"):
        msgs.encode(c)


def test_error_texts_are_truncated():
    w = _wire(examples.lidar_scan(n_points=10))
    w["points"]["dtype"] = "x" * 1000
    text, _ = _reject(w, "dtype")
    assert len(text) < 300


@pytest.mark.parametrize("field, value, match", [
    (("header", "seq"), 1 << 63, "outside"),                 # uint64, above int64
    (("header", "seq"), (1 << 64) - 1, "outside"),
    (("header", "stamp_ns"), -1, "outside"),                 # times >= 0
    (("header", "pub_time_ns"), -5, "outside"),
])
def test_decoder_enforces_int64_and_non_negative_times(field, value, match):
    w = _wire(examples.lidar_scan(n_points=10))
    target = w
    for k in field[:-1]:
        target = target[k]
    target[field[-1]] = value
    _reject(msgpack.packb(w, use_bin_type=True), match)


def test_the_int64_bounds_themselves_are_accepted():
    m = examples.lidar_scan(n_points=10)
    for seq in (-(1 << 63), (1 << 63) - 1):
        m.header.seq = seq
        assert msgs.decode(msgs.encode(m)).header.seq == seq


def test_encoder_enforces_the_spec():
    m = examples.lidar_scan(n_points=10)
    m.header.seq = 1 << 64
    with pytest.raises(msgs.MessageError, match="outside"):  # was OverflowError from msgpack
        msgs.encode(m)
    m = examples.lidar_scan(n_points=10)
    m.header.seq = 1 << 63
    with pytest.raises(msgs.MessageError, match="outside"):  # was packed as uint64
        msgs.encode(m)
    m = examples.lidar_scan(n_points=10)
    m.header.frame_id = None
    with pytest.raises(msgs.MessageError, match="expected a string"):  # was sent as "None"
        msgs.encode(m)
    m = examples.lidar_scan(n_points=10)
    m.header.stamp_ns = -1
    with pytest.raises(msgs.MessageError, match="outside"):
        msgs.encode(m)
    m = examples.lidar_scan(n_points=10)
    m.snapshot = None
    with pytest.raises(msgs.MessageError, match="expected an int"):
        msgs.encode(m)
    c = examples.channel_state()
    c.summary["k_factor_db"] = None
    with pytest.raises(msgs.MessageError, match="expected a float"):
        msgs.encode(c)


def test_numpy_scalars_still_encode():
    m = examples.lidar_scan(n_points=10)
    m.snapshot = np.int64(5)
    m.header.seq = np.int32(3)
    d = msgs.decode(msgs.encode(m))
    assert d.snapshot == 5 and d.header.seq == 3 and type(d.snapshot) is int
