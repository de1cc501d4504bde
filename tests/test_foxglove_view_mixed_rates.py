"""Re-review (Foxglove view frames): a real two-vehicle recording whose LiDARs run at different rates (Car1 at
10 Hz, Car2 at 20 Hz, stamps aligned on Car1's sweeps). The new frame gathering (ViewPublisher._gather /
flush) draws every 20 Hz frame: the ones only Car2 has are flushed as a SceneUpdate holding Car2's box and the
`links` entity with *no* lines. The `links` entity has one id, so each such update replaces the Car1-Car2 line
with nothing: the link line blinks off and on at 10 Hz in Foxglove although both vehicles are present. Before
the change /scene/vehicles was drawn only when the stamps agreed, and every update carried the line."""
import pytest

pytest.importorskip("foxglove")

from msgs import examples  # noqa: E402
from runtime.bag import BagWriter  # noqa: E402

pytestmark = [pytest.mark.timeout(30), pytest.mark.filterwarnings("ignore::DeprecationWarning")]


def test_link_line_is_not_erased_by_the_faster_sensors_frames(tmp_path):
    from runtime.bag_export import export_foxglove
    from somv2v.view.decode import read_mcap
    bag = tmp_path / "mixed_rates.mcap"
    with BagWriter(bag) as w:
        for k in range(40):                      # 2 s
            t = k * 50_000_000 + 10**9
            if k % 2 == 0:                       # Car1: 10 Hz
                w.write_message("/Car1/lidar", examples.lidar_scan("Car1", seq=k // 2, n_points=10, stamp_ns=t),
                                log_time_ns=t, publish_time_ns=t)
            w.write_message("/Car2/lidar", examples.lidar_scan("Car2", seq=k, n_points=10, stamp_ns=t),
                            log_time_ns=t, publish_time_ns=t)
    out = tmp_path / "view.mcap"
    export_foxglove(bag, out)
    updates = [m for topic, _, _, m in read_mcap(out) if topic == "/scene/vehicles"]
    assert updates
    links = [e for u in updates for e in u.entities if e.id == "links"]
    empty = [e for e in links if not e.lines]
    assert not empty, (f"{len(empty)} of {len(links)} /scene/vehicles updates replace the Car1-Car2 link line "
                       "with none (frames of Car2 alone)")
