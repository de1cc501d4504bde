"""The codec's fast paths (msgs/codec.py ``_fast_encode``, ``_fast_value``) give what the checked ones give.

Issue 13: building a location text and an error closure for every field was half the decode time of a
ScattererMap and most of the encode time of a ChannelState. The fast paths skip that and hand anything
unusual to the checked code, so on every input the result, or the error text, must be the checked code's
own. Checked here on valid messages of every type and on the bus fuzz corpus (hostile payloads)."""
import msgpack
import numpy as np
import pytest

import msgs
from msgs import codec, examples, fuzz
from msgs.schema import FIELDS


def _checked_wire(msg) -> dict:
    name = type(msg).__name__
    out = {"_schema": "somv2v", "_v": 1, "_type": name}
    for key, spec in FIELDS[name].items():
        out[key] = codec._encode_value(getattr(msg, key), spec, f"{name}.{key}")
    return out


def _checked_decode(data):
    """decode() with the fast path switched off: the checked decoder alone."""
    real = codec._fast_fields
    codec._fast_fields = lambda obj, spec: (_ for _ in ()).throw(codec._Fallback())
    try:
        return _outcome(lambda: msgs.decode(data))
    finally:
        codec._fast_fields = real


def _outcome(fn):
    try:
        m = fn()
    except msgs.MessageError as exc:
        return ("error", str(exc))
    return ("ok", type(m).__name__, msgpack.packb(_checked_wire(m), use_bin_type=True))


def _messages():
    state = examples.channel_state("Car1-Car2", seq=7, n_paths=12)
    state.doppler_hz = state.doppler_hz.astype(np.float32)   # the channel model's dtype: cast on the way out
    state.timings_ms = {"a": np.float64(1.5), "b": np.float32(2.0), "c": 3}
    return [examples.lidar_scan(n_points=500), examples.scatterer_map(), state, examples.channel_state(n_paths=0)]


@pytest.mark.parametrize("msg", _messages(), ids=lambda m: type(m).__name__)
def test_fast_encode_and_decode_equal_the_checked_ones(msg):
    fast = msgs.encode(msg)
    assert fast == msgpack.packb(_checked_wire(msg), use_bin_type=True)
    assert _outcome(lambda: msgs.decode(fast)) == _checked_decode(fast)
    assert _outcome(lambda: msgs.decode(fast))[0] == "ok"


def test_the_fast_encoder_is_used_on_the_node_messages():
    """Otherwise the speed-up is gone without a test noticing: none of the common messages falls back."""
    for msg in _messages():
        name = type(msg).__name__
        for key, spec in FIELDS[name].items():
            codec._fast_encode(getattr(msg, key), spec)   # raises _Fallback if it would fall back


def _encoded(msg, fast=True):
    """msgs.encode's bytes or its error text, with the fast path or (fast=False) the checked encoder alone."""
    real = codec._fast_encode
    if not fast:
        codec._fast_encode = lambda value, spec, dims=None: (_ for _ in ()).throw(codec._Fallback())
    try:
        return ("ok", msgs.encode(msg))
    except msgs.MessageError as exc:
        return ("error", str(exc))
    finally:
        codec._fast_encode = real


@pytest.mark.parametrize("value", [np.int64(5), True, 2**63, -1, None, 1.0])
def test_odd_header_values_encode_as_the_checked_encoder_does(value):
    m = examples.channel_state()
    m.header.seq = value
    assert _encoded(m) == _encoded(m, fast=False)


@pytest.mark.parametrize("field,value", [
    ("gain", np.ones(8, np.complex64)),              # complex for complex: cast, as the checked encoder does
    ("delay_s", np.ones(8, np.complex128)),          # complex for real: refused
    ("delay_s", np.ones(16)[::2]),                   # not contiguous
    ("delay_s", [0.1] * 8),                          # a list, not an array
    ("delay_s", np.array(["a"] * 8, object)),        # cannot be cast
    ("link", "x" * 70000),                           # too long
    ("link", "é" * 20000),                           # short in characters, long in UTF-8 bytes
    ("link", None),
    ("summary", {"k_factor_db": None}),
    ("summary", {}),
    ("timings_ms", {"a": "1"}),
    ("timings_ms", {"a": True}),
    ("timings_ms", {str(i): 1.0 for i in range(200)}),
    ("sources", ()),
    ("sources", [None, None]),
    ("header", np.float64(1.0)),                     # a numpy scalar where a map belongs: IndexError inside
    ("summary", np.float64(1.0)),
])
def test_odd_fields_encode_or_fail_as_the_checked_encoder_does(field, value):
    m = examples.channel_state(n_paths=8)
    setattr(m, field, value)
    assert _encoded(m) == _encoded(m, fast=False)


def test_hostile_payloads_decode_as_the_checked_decoder_does():
    seen = set()
    for kind, frames, _ in fuzz.corpus(3000, seed=3, huge_every=0):
        payload = frames[-1]
        assert _outcome(lambda: msgs.decode(payload)) == _checked_decode(payload), kind
        seen.add(kind)
    assert {"valid", "out_of_range", "confused", "bitflip", "truncated"} <= seen


def test_a_lone_surrogate_fails_as_in_the_checked_encoder():
    """Found in review: the fast path passed '\\ud800' on (UTF-8 cannot encode it), so a later bad field's error
    text came out instead of the checked encoder's, and to_wire returned a map the checked code refuses."""
    m = examples.channel_state(n_paths=8)
    m.link = "\ud800"
    m.delay_s = np.array(["a"] * 8, object)
    assert _encoded(m) == _encoded(m, fast=False)
    assert "UnicodeEncodeError" in _encoded(m)[1]
    m = examples.channel_state(n_paths=8)
    m.header.frame_id = "\udcff"
    with pytest.raises(UnicodeEncodeError):
        msgs.to_wire(m)
    m.header.frame_id = "é" * 10                     # not ASCII, but fine: the checked encoder takes it
    assert _encoded(m) == _encoded(m, fast=False) and _encoded(m)[0] == "ok"
