"""Review (wire contract vs msgs/ros2/somv2v_msgs/msg/*.msg): what `bag export --ros2` writes must hold what
the codec sends, or say it cannot (ros2_problem, as it does for n_valid and the header stamp)."""
import re
from pathlib import Path

import pytest

pytest.importorskip("rosbags")

import msgs
from msgs import examples
from msgs.schema import FIELDS
from somv2v.io.ros2_export import MSG_DIR, Ros2Converter, ros2_problem, typestore

README = Path(msgs.__file__).resolve().parent / "README.md"


@pytest.mark.parametrize("seq", [2**32 + 5, -1])
def test_a_source_seq_outside_uint32_is_refused_or_kept(seq):
    """Source.seq is int64 on the wire (msgs/README.md: every int is signed 64-bit), uint32 in Source.msg;
    the converter masks it (& 0xFFFFFFFF) and ros2_problem says nothing: 2**32 + 5 is written as 5, -1 as
    4294967295, silently."""
    st = examples.channel_state()
    st.sources[0].seq = seq
    st = msgs.decode(msgs.encode(st))            # a valid ChannelState
    if ros2_problem("/links/Car1-Car2/channel", st) is not None:
        return                                   # refused in one line, as an n_valid outside uint32 is: fine
    ts = typestore()
    raw = ts.serialize_cdr(Ros2Converter(ts).channel_state(st), "somv2v_msgs/msg/ChannelState")
    back = ts.deserialize_cdr(raw, "somv2v_msgs/msg/ChannelState")
    assert back.sources[0].seq == seq, f"source seq {seq} exported as {back.sources[0].seq}"


def _msg_fields(name: str) -> set:
    out = set()
    for line in (MSG_DIR / f"{name}.msg").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            out.add(line.split()[1])
    return out


# the flattening msgs/README.md's "As ROS 2 messages" describes, wire field -> .msg fields
_RENAMED = {"gain": {"gain_re", "gain_im"}, "header.stamp_ns": {"header"}, "header.frame_id": {"header"}}


@pytest.mark.parametrize("name", ["ChannelState", "ScattererMap"])
def test_every_field_the_codec_sends_is_in_the_ros2_msg_or_said_to_be_left_out(name):
    have = _msg_fields(name)
    ros2_doc = README.read_text().split("## As ROS 2 messages", 1)[1]
    missing = []
    for key, spec in FIELDS[name].items():
        leaves = [f"{key}.{k}" for k in spec[1]] if key in ("header", "summary") else [key]
        for leaf in leaves:
            want = _RENAMED.get(leaf, {leaf.split(".", 1)[1] if leaf.startswith("summary.") else leaf})
            if not want <= have and leaf not in ros2_doc and leaf.rsplit(".", 1)[-1] not in ros2_doc:
                missing.append(leaf)
    # header.seq, header.pub_time_ns and timings_ms have no field in the .msg and the README does not say so
    assert not missing, f"{name}: sent on the wire, not in {name}.msg, not said to be left out: {missing}"
