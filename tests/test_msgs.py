"""The wire contract: round trips, zero-copy decode, strict validation, and a decode by the spec alone."""
import msgpack
import numpy as np
import pytest

import msgs
from msgs import examples


def _roundtrip(m):
    return msgs.decode(msgs.encode(m))


def test_lidar_scan_roundtrip_keeps_every_field():
    m = examples.lidar_scan("Car3", seq=7, n_points=500)
    m.header.pub_time_ns = 123456789
    d = _roundtrip(m)
    assert d.header == m.header and d.vehicle == "Car3" and d.snapshot == 7
    assert d.points.dtype == np.float32 and d.points.shape == (500, 3)
    np.testing.assert_array_equal(d.points, m.points)
    np.testing.assert_array_equal(d.pose, m.pose)
    np.testing.assert_array_equal(d.velocity, m.velocity)


def test_scatterer_map_and_channel_state_roundtrip():
    s = examples.scatterer_map(seq=3)
    d = _roundtrip(s)
    np.testing.assert_array_equal(d.density, s.density)
    np.testing.assert_array_equal(d.features, s.features)
    np.testing.assert_array_equal(d.scatterer_cluster, s.scatterer_cluster)
    assert d.sources == s.sources and d.timings_ms == s.timings_ms
    c = examples.channel_state(seq=4)
    e = _roundtrip(c)
    assert e.gain.dtype == np.complex64
    np.testing.assert_array_equal(e.gain, c.gain)
    np.testing.assert_array_equal(e.kind, c.kind)
    assert e.summary == c.summary and e.link == c.link


def test_empty_arrays_roundtrip():
    m = examples.lidar_scan(n_points=0)
    assert _roundtrip(m).points.shape == (0, 3)
    c = examples.channel_state(n_paths=0)
    assert _roundtrip(c).delay_s.shape == (0,)


def test_decoded_arrays_are_views_not_copies():
    # np.frombuffer over msgpack's bin: read-only and backed by the bytes object, not an owned copy
    d = _roundtrip(examples.lidar_scan(n_points=2000))
    assert not d.points.flags.writeable
    assert not d.points.flags.owndata
    assert isinstance(d.points.base, (bytes, memoryview, np.ndarray))


def test_encoder_casts_wrong_dtype_but_rejects_complex_into_real():
    m = examples.lidar_scan()
    m.points = m.points.astype(np.float64)
    assert _roundtrip(m).points.dtype == np.float32
    c = examples.channel_state()
    c.delay_s = c.delay_s.astype(np.complex128)
    with pytest.raises(msgs.MessageError, match="complex"):
        msgs.encode(c)


def _wire(m):
    return msgpack.unpackb(msgs.encode(m), raw=False)


def _bad(obj, match):
    with pytest.raises(msgs.MessageError, match=match):
        msgs.decode(msgpack.packb(obj, use_bin_type=True))


def test_wrong_version_is_rejected_with_the_version_in_the_message():
    w = _wire(examples.lidar_scan())
    w["_v"] = msgs.SCHEMA_VERSION + 1
    _bad(w, f"schema version {msgs.SCHEMA_VERSION + 1}")


@pytest.mark.parametrize("mutate, match", [
    (lambda w: w.pop("vehicle"), "missing field"),
    (lambda w: w.update(extra=1), "unknown field"),
    (lambda w: w.update(_type="Nope"), "unknown _type"),
    (lambda w: w.update(_schema="ros"), "_schema"),
    (lambda w: w["points"].update(dtype="<f8"), "dtype"),
    (lambda w: w["points"].update(shape=[10, 4]), "dim 1"),
    (lambda w: w["points"].update(shape=[10]), "dims"),
    (lambda w: w["points"].update(data=w["points"]["data"][:-1]), "bytes"),
    (lambda w: w["pose"].update(shape=[5]), "expected 4"),
    (lambda w: w["header"].pop("seq"), "keys"),
    (lambda w: w["header"].update(seq="one"), "expected an int"),
    (lambda w: w.update(vehicle=3), "expected a string"),
    (lambda w: w["points"].update(shape=[1 << 20, 1 << 10, 3][:2]), "elements|bytes|dim"),
])
def test_malformed_lidar_scan_fields_are_named(mutate, match):
    w = _wire(examples.lidar_scan(n_points=10))
    mutate(w)
    _bad(w, match)


def test_per_path_arrays_must_agree_in_length():
    w = _wire(examples.channel_state(n_paths=5))
    w["doppler_hz"] = {"dtype": "<f8", "shape": [4], "data": np.zeros(4).tobytes()}
    _bad(w, "P=4")


def test_garbage_bytes_and_expected_type():
    for junk in (b"", b"\xc1", b"\x93\x01\x02", b"not msgpack at all \xff\xfe"):
        with pytest.raises(msgs.MessageError):
            msgs.decode(junk)
    with pytest.raises(msgs.MessageError, match="expected a ChannelState"):
        msgs.decode(msgs.encode(examples.lidar_scan()), expected_type="ChannelState")


def test_decode_by_the_readme_spec_alone():
    """What another language does: plain msgpack, then raw buffers by dtype and shape."""
    c = examples.channel_state(n_paths=6)
    obj = msgpack.unpackb(msgs.encode(c), raw=False)
    assert (obj["_schema"], obj["_v"], obj["_type"]) == ("somv2v", 1, "ChannelState")
    g = obj["gain"]
    assert g["dtype"] == "<c8"
    raw = np.frombuffer(g["data"], "<f4").reshape(-1, 2)  # interleaved (re, im) float32 pairs
    np.testing.assert_array_equal(raw[:, 0] + 1j * raw[:, 1], c.gain)
    assert set(obj["summary"]) == set(msgs.SUMMARY_KEYS)


def test_json_schema_covers_every_field():
    from msgs.jsonschema import json_schema
    for name in ("LidarScan", "ScattererMap", "ChannelState"):
        s = json_schema(name)
        w = _wire({"LidarScan": examples.lidar_scan, "ScattererMap": examples.scatterer_map,
                   "ChannelState": examples.channel_state}[name]())
        assert set(s["required"]) == set(w)


@pytest.mark.parametrize("version", [True, 1.0, 2, "1"])
def test_the_schema_version_must_be_the_int_1(version):
    """A client probe (22nd session): `_v: true` and `_v: 1.0` were read as version 1 (the spec: an int, 1)."""
    o = msgpack.unpackb(msgs.encode(examples.lidar_scan(n_points=3)), raw=False)
    o["_v"] = version
    with pytest.raises(msgs.MessageError, match="schema version"):
        msgs.decode(msgpack.packb(o, use_bin_type=True))
