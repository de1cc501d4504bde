"""Review (msgs/README.md "In MCAP bags": `sequence` = header `seq`): header.seq is a signed 64-bit int on the
wire, MCAP's sequence a uint32; runtime/bag.py BagWriter.write stores `seq & 0xFFFFFFFF`, so the record's
sequence is not the header's seq past 2**32 - 1 or below 0, and the spec does not say it is cut."""
from pathlib import Path

import pytest
from mcap.reader import make_reader

import msgs
from msgs import examples
from runtime.bag import BagWriter

README = Path(msgs.__file__).resolve().parent / "README.md"


@pytest.mark.parametrize("seq", [2**32 + 3, -2])
def test_mcap_sequence_is_the_header_seq_or_the_spec_says_how_it_is_cut(seq, tmp_path):
    st = examples.channel_state(seq=1)
    st.header.seq = seq
    w = BagWriter(tmp_path / "a.mcap")
    w.write_message("/links/Car1-Car2/channel", st)
    w.close()
    with open(tmp_path / "a.mcap", "rb") as f:
        (_, _, rec), = list(make_reader(f).iter_messages())
    bag_doc = README.read_text().split("## In MCAP bags", 1)[1].split("## As ROS 2", 1)[0]
    if any(w in bag_doc for w in ("32 bits", "2³²", "2**32", "modulo", "uint32")):
        return   # documented
    assert rec.sequence == seq, f"header seq {seq} stored as MCAP sequence {rec.sequence}"
