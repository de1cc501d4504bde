"""Review (wire contract): a ScattererMap's `sources` may be none by msgs/README.md's ScattererMap table
("the Tx scan, then the Rx scan (or none, from a producer that keeps no record)"), and the dataclass's
default is an empty list, but the codec refuses anything but exactly two sources, both ways."""
import dataclasses
from pathlib import Path

import msgpack
import pytest

import msgs
from msgs import examples

README = Path(msgs.__file__).resolve().parent / "README.md"


def _scattermap_section() -> str:
    text = README.read_text()
    return text[text.index("## ScattererMap"):text.index("### Frames")]


def test_scatterer_map_with_no_sources_as_the_spec_allows_round_trips():
    assert "or none" in _scattermap_section()   # the spec's permission this test holds the codec to
    m = examples.scatterer_map()
    m.sources = []
    back = msgs.decode(msgs.encode(m))            # MessageError: "0 entries, the spec says exactly 2"
    assert back.sources == []


def test_scatterer_map_with_no_sources_from_another_producer_decodes():
    # a stranger's producer that keeps no record writes an empty msgpack array, as the table allows
    wire = msgpack.unpackb(msgs.encode(examples.scatterer_map()))
    wire["sources"] = []
    assert msgs.decode(msgpack.packb(wire, use_bin_type=True)).sources == []


@pytest.mark.parametrize("name", ["ScattererMap", "ChannelState"])
def test_every_dataclass_default_is_encodable(name):
    """msgs/types.py gives `sources` a default (an empty list): a message built with its defaults must encode."""
    base = {"ScattererMap": examples.scatterer_map, "ChannelState": examples.channel_state}[name]()
    defaults = {f.name: f.default_factory() for f in dataclasses.fields(base)
                if f.default_factory is not dataclasses.MISSING}
    for key, value in defaults.items():
        if key in ("scatterers", "scatterer_class", "scatterer_cluster"):
            continue   # K = 0 must come together (each alone is a K mismatch, rightly refused)
        m = dataclasses.replace(base, **{key: value})
        msgs.encode(m)   # sources=[] -> MessageError
