"""The encoder checks array shapes as the decoder does (a client probe, 21st session): a LidarScan with (N, 4)
points (x, y, z, intensity), (3, N) or flat points, or a 4 x 4 pose was encoded and counted as sent, then every
subscriber dropped it as malformed, with a warning cut before the shape."""
import logging

import numpy as np
import pytest

import msgs
from msgs import examples


def _scan(**fields):
    m = examples.lidar_scan(n_points=100)
    for k, v in fields.items():
        setattr(m, k, v)
    return m


@pytest.mark.parametrize("fields,needle", [
    ({"points": np.zeros((100, 4), np.float32)}, "LidarScan.points: shape [100, 4]: dim 1 is 4, expected 3"),
    ({"points": np.zeros((3, 100), np.float32)}, "LidarScan.points: shape [3, 100]: dim 1 is 100, expected 3"),
    ({"points": np.zeros(300, np.float32)}, "LidarScan.points: shape [300] has 1 dims, expected 2"),
    ({"points": None}, "LidarScan.points: expected an array, got None"),
    ({"pose": np.eye(4)}, "LidarScan.pose: shape [4, 4] has 2 dims"),
    ({"pose": np.zeros(3)}, "LidarScan.pose: shape [3]: dim 0 is 3"),
])
def test_a_wrong_shape_is_refused_where_it_is_made(fields, needle):
    with pytest.raises(msgs.MessageError) as e:
        msgs.encode(_scan(**fields))
    assert needle in str(e.value)


def test_named_dimensions_must_agree_across_fields():
    m = examples.channel_state(n_paths=8)
    m.delay_s = m.delay_s[:5]    # 5 delays beside 8 gains
    with pytest.raises(msgs.MessageError, match="but"):
        msgs.encode(m)


def test_what_the_decoder_takes_still_encodes():
    for m in (examples.lidar_scan(n_points=0), examples.lidar_scan(n_points=50), examples.scatterer_map(),
              examples.channel_state(n_paths=0), examples.channel_state(n_paths=12)):
        assert type(msgs.decode(msgs.encode(m))) is type(m)
    m = examples.lidar_scan(n_points=10)
    m.points = m.points.astype(np.float64).T.copy().T   # Fortran order, float64: cast and made contiguous
    assert msgs.decode(msgs.encode(m)).points.shape == (10, 3)


def test_the_subscribers_warning_keeps_the_whole_reason(bus, caplog):
    from runtime.transport import Node
    node = Node("t")
    node.subscribe("/Car1/lidar", "LidarScan")
    wire = msgs.codec.to_wire(examples.lidar_scan(n_points=100))
    wire["points"] = {"dtype": "<f4", "shape": [100, 4], "data": bytes(1600)}
    import msgpack
    with caplog.at_level(logging.WARNING):
        assert node.decode("/Car1/lidar", msgpack.packb(wire, use_bin_type=True)) is None
    node.close()
    assert "shape [100, 4]: dim 1 is 4, expected 3" in caplog.text
