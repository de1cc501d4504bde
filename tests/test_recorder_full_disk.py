"""Review (bag faults): a recorder (re)started on a full disk leaves an empty NAME-N.mcap on each try.

nodes/recorder.py deletes the file of a failed recording only when ``writer.count == 0``, but on a live bus
messages reach the writer (count > 0) before the first 1 s flush hits ENOSPC, so the 0-byte file stays, and
the error line tells the user to `bag recover` it. In a launch with respawn this leaves rec.mcap, rec-1.mcap,
rec-2.mcap, ... all 0 bytes (reproduced on a 2 MB tmpfs). On a normal stop whose close() fails the same
way, the last line still says "wrote N messages" of a 0-byte file.
"""
import errno
import io
import logging

import pytest

import msgs
from msgs import examples
from runtime import bag

pytestmark = pytest.mark.timeout(30)


class _FullRaw(io.FileIO):
    """A file on a full disk: opening works, every write of bytes to it fails with ENOSPC."""

    def write(self, b):
        if len(b):
            raise OSError(errno.ENOSPC, "No space left on device")
        return 0


def _full_disk(monkeypatch):
    def init(self, path):
        self.f = io.BufferedRandom(_FullRaw(str(path), "w+"))
    monkeypatch.setattr(bag._Stream, "__init__", init)


def _fake_node(stop_after=None):
    scan = examples.lidar_scan("Car1", seq=0, n_points=200)
    payload = msgs.encode(scan)

    class Node:
        def __init__(self, *a, **k):
            self.counters, self.master_uri, self.keep_raw, self.subs = {}, "tcp://127.0.0.1:1", False, {}
            self.timers, self.polls = [], 0

        def timer(self, period, fn):
            self.timers.append(fn)

        def subscribe(self, *a, **k):
            pass

        def count(self, key, n=1):
            self.counters[key] = self.counters.get(key, 0) + n
            return self.counters[key]

        def poll(self, timeout_s):
            self.polls += 1
            if self.polls > 3:           # a second has passed: the recorder's timers run (its flush)
                for fn in self.timers:
                    fn()
            return [("/Car1/lidar", (msgs.decode(payload), payload), 10**18 + self.polls)]

        def close(self):
            pass
    return Node


def test_a_recorder_on_a_full_disk_leaves_no_empty_bag(tmp_path, monkeypatch):
    import nodes.recorder as rec
    _full_disk(monkeypatch)
    monkeypatch.setattr(rec, "Node", _fake_node())
    monkeypatch.setattr(rec.master, "request", lambda *a, **k: None)
    out = tmp_path / "rec.mcap"
    with pytest.raises(OSError) as info:
        rec.main({"output": str(out)}, {}, "recorder", lambda: False)
    assert info.value.errno == errno.ENOSPC
    left = {p.name: p.stat().st_size for p in tmp_path.iterdir()}
    # nothing reached the disk: nothing to recover, so no (empty) file should be left behind
    assert not any(size == 0 for size in left.values()), f"empty bag(s) left behind: {left}"


def test_a_stop_whose_close_fails_on_a_full_disk_does_not_say_it_wrote_the_messages(tmp_path, monkeypatch,
                                                                                   caplog):
    import nodes.recorder as rec
    _full_disk(monkeypatch)
    monkeypatch.setattr(rec, "Node", _fake_node())
    monkeypatch.setattr(rec.master, "request", lambda *a, **k: None)
    out = tmp_path / "rec.mcap"
    polls = {"n": 0}

    def should_stop():
        polls["n"] += 1
        return polls["n"] > 2      # Ctrl-C before the first flush: close() is the first write to the disk
    with caplog.at_level(logging.INFO, logger="recorder"), pytest.raises(OSError) as info:
        rec.main({"output": str(out)}, {}, "recorder", should_stop)   # a stop that could not finish: not rc 0
    assert info.value.errno == errno.ENOSPC and str(out) in str(info.value)
    assert out.stat().st_size == 0 if out.exists() else True
    wrote = [r.getMessage() for r in caplog.records if r.getMessage().startswith("wrote ")]
    assert not wrote, f"claims success for a bag that could not be written: {wrote}"
