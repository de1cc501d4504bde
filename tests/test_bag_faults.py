"""Bags that survive (issue 14, findings 4-6): a SIGKILLed recording is recovered, an unwritable message is skipped,
replay streams, -r 0 delivers everything, loops keep period and stamps continuous; synthetic spins at rate 0."""
import os
import re
import signal
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import pytest

import msgpack
import msgs
from msgs import examples
from runtime import master
from runtime.bag import BagError, BagWriter, bag_info, read_bag
from runtime.graph import free_port, stop_process
from tests.master_wait import wait_for_master

pytestmark = pytest.mark.timeout(120)
ROOT = Path(__file__).resolve().parent.parent


def _spawn(node, *args, env):
    return subprocess.Popen([sys.executable, "-m", "runtime.runner", node, *args], env=env, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "runtime.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=60, env=env)


def _record_synthetic(bus, out, *sim_args):
    """A recorder into ``out`` and a synthetic LiDAR (``sim_args``) that waits for it, both reaped by ``bus``."""
    env, procs = bus
    rec = _spawn("recorder", f"output:={out}", env=env)
    procs.append(rec)
    src = _spawn("synthetic_lidar", *sim_args, "wait_subscribers:=true", env=env)
    procs.append(src)
    return rec, src


@pytest.fixture
def bus(tmp_path):
    env = dict(os.environ, SOMV2V_MASTER_URI=f"tcp://127.0.0.1:{free_port()}")
    procs = [_spawn("master", env=env)]
    wait_for_master(env["SOMV2V_MASTER_URI"], proc=procs[0])
    yield env, procs
    for p in procs:
        stop_process(p, 5)


def _write(path, frames=10, vehicles=("Car1",), period_ns=100_000_000, n_points=50, **kw):
    with BagWriter(path, **kw) as w:
        for seq in range(frames):
            for v in vehicles:
                w.write_message(f"/{v}/lidar", examples.lidar_scan(v, seq=seq, n_points=n_points,
                                                                   stamp_ns=seq * period_ns))
    return path


def _stream_reader_messages(path) -> int:
    """How many whole Message records the MCAP stream reader finds before the file breaks off."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader
    n = 0
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f).records:
                n += isinstance(rec, Message)
        except Exception:
            pass
    return n


def test_sigkilled_recording_is_recovered_and_info_points_to_recover(tmp_path, bus):
    env, _ = bus
    out = tmp_path / "killed.mcap"
    rec, src = _record_synthetic(bus, out, "vehicles:=[Car1,Car2]", "rate_hz:=20", "n_points:=3000")
    time.sleep(3.5)
    assert rec.poll() is None and src.poll() is None
    rec.kill()  # SIGKILL: no summary, no footer, a chunk cut off
    rec.wait(5)
    r = _cli("bag", "info", str(out), env=env)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "somv2v bag recover" in r.stderr, r.stderr
    r = _cli("bag", "play", str(out), env=env)
    assert r.returncode == 2 and "somv2v bag recover" in r.stderr, r.stderr
    fixed = tmp_path / "fixed.mcap"
    r = _cli("bag", "recover", str(out), "-o", str(fixed), env=env)
    assert r.returncode == 0, r.stderr
    info = bag_info(fixed)
    assert info["messages"] == _stream_reader_messages(out) > 20  # every complete message, ~1 s flushes
    for topic in ("/Car1/lidar", "/Car2/lidar"):
        seqs = [msgs.decode(m.payload).header.seq for m in read_bag(fixed, [topic])]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # no hole in what came back


def test_recover_keeps_every_message_of_the_complete_chunks(tmp_path):
    full = _write(tmp_path / "full.mcap", frames=300, n_points=400, chunk_size=1 << 16)
    data = full.read_bytes()
    from mcap.reader import make_reader
    with open(full, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    cut = len(data) * 3 // 5
    whole = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
    from mcap.data_stream import ReadDataStream
    from mcap.reader import breakup_chunk
    from mcap.records import Chunk, Message
    expect = 0  # the messages of the chunks that lie wholly before the cut
    with open(full, "rb") as f:
        for c in whole:
            f.seek(c.chunk_start_offset + 1 + 8)
            expect += sum(isinstance(r, Message) for r in breakup_chunk(Chunk.read(ReadDataStream(f))))
    (tmp_path / "cut.mcap").write_bytes(data[:cut])
    with pytest.raises(BagError, match="bag recover"):
        bag_info(tmp_path / "cut.mcap")
    from runtime.bag import recover_bag
    r = recover_bag(tmp_path / "cut.mcap", tmp_path / "back.mcap")
    assert r["messages"] == expect > 100 and bag_info(tmp_path / "back.mcap")["messages"] == expect
    with pytest.raises(BagError, match="no complete"):
        (tmp_path / "junk.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 100)
        recover_bag(tmp_path / "junk.mcap", tmp_path / "junk-back.mcap")


def test_recorder_skips_and_counts_a_message_it_cannot_write(tmp_path, bus):
    from runtime.transport import Node
    env, procs = bus
    out = tmp_path / "rec.mcap"
    rec = _spawn("recorder", f"output:={out}", env=env)
    procs.append(rec)
    with Node("_bad_pub", master_uri=env["SOMV2V_MASTER_URI"]) as node:
        pub = node.advertise("/Car1/lidar", "LidarScan")
        assert node.wait_for_subscribers(timeout_s=20)
        for seq in range(6):
            m = examples.lidar_scan("Car1", seq=seq, n_points=20)
            m.header.pub_time_ns = time.time_ns()
            raw = msgs.encode(m)
            if seq == 2:
                # A peer that does not use our encoder sends pub_time_ns = -1, which the review's
                # recorder decoded and then died on (MCAP times are u64). The codec now refuses
                # negative times on both sides (issue 15), so the recorder counts it as malformed;
                # its own write guard (skipped) stays for anything else MCAP cannot store.
                d = msgpack.unpackb(raw, raw=False, strict_map_key=False)
                d["header"]["pub_time_ns"] = -1
                raw = msgpack.packb(d, use_bin_type=True)
            pub.publish_raw(raw)
            node.spin_once(0.05)
        end = time.monotonic() + 3
        while time.monotonic() < end:
            node.spin_once(0.1)
        rep = master.request({"op": "list"}, env["SOMV2V_MASTER_URI"])
        recorder = next(n for n in rep["nodes"] if n["node"].startswith("recorder"))
    assert rec.poll() is None, rec.stdout.read()  # still recording
    bad = recorder["subs"]["/Car1/lidar"]["malformed"] + recorder.get("counters", {}).get("skipped", 0)
    assert bad == 1
    rec.send_signal(signal.SIGINT)
    assert rec.wait(5) == 0
    seqs = [msgs.decode(m.payload).header.seq for m in read_bag(out)]
    assert seqs == [0, 1, 3, 4, 5]  # the file is whole and holds the others


def test_a_respawned_recorder_does_not_overwrite_the_bag_of_the_one_that_died(tmp_path):
    from nodes.recorder import free_name
    p = _write(tmp_path / "a.mcap", frames=2)
    assert free_name(str(tmp_path / "b.mcap")) == str(tmp_path / "b.mcap")
    assert free_name(str(p)) == str(tmp_path / "a-1.mcap")


def test_replay_rate_0_delivers_everything(tmp_path, bus):
    from runtime.client import Subscriber
    env, procs = bus
    p = _write(tmp_path / "a.mcap", frames=25, vehicles=("Car1", "Car2"))
    with Subscriber(["/Car1/lidar", "/Car2/lidar"], "LidarScan", master_uri=env["SOMV2V_MASTER_URI"]) as sub:
        rp = _spawn("replay", f"bag:={p}", "rate:=0", env=env)  # no wait_subscribers: rate 0 waits by itself
        procs.append(rp)
        got = []
        end = time.monotonic() + 30
        while time.monotonic() < end:
            r = sub.recv(0.2)
            if r:
                got.append((r[0], r[1].header.seq))
            elif rp.poll() is not None:
                break
        assert rp.wait(5) == 0
    assert len(got) == 50 and len(set(got)) == 50


def test_loop_keeps_the_period_and_continuous_stamps_also_with_start(tmp_path, bus):
    from runtime.client import Subscriber
    env, procs = bus
    p = _write(tmp_path / "a.mcap", frames=5, period_ns=200_000_000)  # stamps 0.0 .. 0.8 s, 5 Hz
    with Subscriber(["/Car1/lidar"], "LidarScan", master_uri=env["SOMV2V_MASTER_URI"]) as sub:
        rp = _spawn("replay", f"bag:={p}", "rate:=2", "loop:=true", "start:=0.4", "wait_subscribers:=true", env=env)
        procs.append(rp)
        got = []
        end = time.monotonic() + 20
        while len(got) < 10 and time.monotonic() < end:
            r = sub.recv(0.2)
            if r:
                got.append((r[1].header.stamp_ns, r[2]))
        rp.send_signal(signal.SIGTERM)
        rp.wait(5)
    assert len(got) == 10
    stamps = [s for s, _ in got]
    assert stamps == [400_000_000 + i * 200_000_000 for i in range(10)]  # 0.4, 0.6, 0.8 | 1.0, 1.2, 1.4 | ...
    gaps = [(b - a) / 1e9 for (_, a), (_, b) in zip(got, got[1:])]
    # every gap is one period at rate 2 (0.1 s), across the loop boundaries too (loose: a shared 2-core machine)
    assert all(0.05 < g < 0.16 for g in gaps), gaps


def test_duration_plays_that_span_of_the_bag_and_loops_it(tmp_path, bus):
    """duration (ros2 bag play's --playback-duration): from start, the messages published less than
    duration after the played span's first; with loop that span repeats, stamps continuing. A bad
    duration stops the node with one line."""
    from runtime.client import Subscriber
    env, procs = bus
    p = _write(tmp_path / "a.mcap", frames=5, period_ns=200_000_000)  # stamps 0.0 .. 0.8 s, 5 Hz
    for extra, n_want in ((["duration:=0.4"], 2), (["duration:=0.4", "start:=0.2", "loop:=true"], 6),
                          (["duration:=0"], 5)):
        # a subscriber of its own per case: none of a looping replay's late messages reach the next case
        with Subscriber(["/Car1/lidar"], "LidarScan", master_uri=env["SOMV2V_MASTER_URI"]) as sub:
            rp = _spawn("replay", f"bag:={p}", "rate:=4", "wait_subscribers:=true", *extra, env=env)
            procs.append(rp)
            got, end = [], time.monotonic() + 20
            while time.monotonic() < end and len(got) < n_want + 2:
                r = sub.recv(0.2)
                if r:
                    got.append(r[1].header.stamp_ns)
                elif rp.poll() is not None:
                    break
            if "loop:=true" in extra:
                rp.send_signal(signal.SIGTERM)
                got = got[:n_want]
            assert rp.wait(5) == 0
        start = 200_000_000 if "start:=0.2" in extra else 0
        assert got == [start + i * 200_000_000 for i in range(n_want)], (extra, got)
    r = subprocess.run([sys.executable, "-m", "runtime.runner", "replay", f"bag:={p}", "duration:=-1"],
                       capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode != 0 and "duration -1.0 must be >= 0" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "runtime.runner", "replay", f"bag:={p}", "lead_ms:=-5"],
                       capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode != 0 and "lead_ms -5.0 must be >= 0" in r.stderr and "Traceback" not in r.stderr


def test_replay_streams_the_bag_in_bounded_memory(tmp_path):
    from nodes.replay import messages
    p = _write(tmp_path / "big.mcap", frames=600, n_points=2000, compression="none")  # 24 kB per message
    size = p.stat().st_size
    assert size > 14e6
    tracemalloc.start()
    n, last = 0, -1
    for pub_ns, topic, msg in messages(p):
        assert pub_ns >= last
        last, n = pub_ns, n + 1
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert n == 600
    assert peak < size / 4, f"peak {peak / 1e6:.1f} MB for a {size / 1e6:.1f} MB bag"


def test_synthetic_source_spins_at_rate_0(bus):
    from runtime.client import Subscriber
    env, procs = bus
    with Subscriber(["/Car1/lidar"], "LidarScan", master_uri=env["SOMV2V_MASTER_URI"]) as sub:
        src = _spawn("synthetic_lidar", "vehicles:=[Car1]", "rate_hz:=0", "n_points:=10", env=env)
        procs.append(src)
        n, end = 0, time.monotonic() + 15
        while n < 20 and time.monotonic() < end:
            n += sub.recv(0.2) is not None
    rep = master.request({"op": "list"}, env["SOMV2V_MASTER_URI"])
    assert "synthetic_lidar" in {x["node"] for x in rep["nodes"]}  # it heartbeats
    assert n >= 20


def test_streamed_reading_puts_a_recorded_bag_into_publish_time_order(tmp_path):
    from runtime.bag import iter_bag
    p = tmp_path / "rec.mcap"
    with BagWriter(p, chunk_size=1 << 12) as w:  # small chunks: the order crosses chunk boundaries
        for seq in range(40):
            for k, v in enumerate(("Car1", "Car2")):
                m = examples.lidar_scan(v, seq=seq, n_points=20)
                pub = 1_000_000_000 + seq * 100_000_000 + k * 1_000_000
                # written (log_time) in arrival order: Car2's message of a frame can arrive before Car1's
                log_t = pub + (20_000_000 if k == 0 else 5_000_000)
                w.write(f"/{v}/lidar", "LidarScan", msgs.encode(m), log_t, pub, seq)
    pubs = [m.publish_time_ns for m in iter_bag(p)]
    assert len(pubs) == 80 and pubs == sorted(pubs)
    later = [m.publish_time_ns for m in iter_bag(p, start_offset_ns=2_000_000_000)]
    assert later == pubs[40:]


def test_recover_skips_a_damaged_chunk_and_keeps_the_chunks_after_it(tmp_path):
    """Review (hostile-input probe, eighteenth session): a bag with a few flipped bits in one chunk gave 0
    messages from `bag recover`, which stopped at the first bad CRC, while `bag info`, `play` and `export`
    read it. The damaged chunk is skipped now and the walk goes on with the next record."""
    full = _write(tmp_path / "full.mcap", frames=300, n_points=400, chunk_size=1 << 16)
    data = bytearray(full.read_bytes())
    from mcap.data_stream import ReadDataStream
    from mcap.reader import breakup_chunk, make_reader
    from mcap.records import Chunk, Message
    with open(full, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    per_chunk = []
    with open(full, "rb") as f:
        for c in chunks:
            f.seek(c.chunk_start_offset + 1 + 8)
            per_chunk.append(sum(isinstance(r, Message) for r in breakup_chunk(Chunk.read(ReadDataStream(f)))))
    assert len(chunks) >= 4
    k = len(chunks) // 2                       # flip bits in the compressed data of a middle chunk
    c = chunks[k]
    for off in (c.chunk_start_offset + c.chunk_length - 200, c.chunk_start_offset + c.chunk_length - 900):
        data[off] ^= 0x5A
    (tmp_path / "flipped.mcap").write_bytes(bytes(data[: len(data) * 9 // 10]))   # and cut off, as a killed recording
    from runtime.bag import recover_bag
    r = recover_bag(tmp_path / "flipped.mcap", tmp_path / "back.mcap")
    cut = len(data) * 9 // 10
    whole_after = sum(m for i, (ch, m) in enumerate(zip(chunks, per_chunk))
                      if i > k and ch.chunk_start_offset + ch.chunk_length <= cut)
    assert r["bad_chunks"] == 1
    assert r["messages"] == sum(per_chunk[:k]) + whole_after
    assert whole_after > 0 and bag_info(tmp_path / "back.mcap")["messages"] == r["messages"]


def test_recover_keeps_a_channel_whose_definition_sat_in_the_damaged_chunk(tmp_path):
    """Review (eighteenth session): the writer defines a channel once, in the chunk open when its first message
    came; with that chunk damaged, every later message of the channel was dropped, though a finished file
    repeats the channel in its summary. Recovery reads the schemas and channels of the whole file first."""
    from mcap.reader import make_reader
    p = tmp_path / "late.mcap"
    with BagWriter(p, chunk_size=1 << 16) as w:
        for seq in range(200):
            for v in ("Car1",) if seq < 100 else ("Car1", "Car2"):   # Car2's channel first comes in a later chunk
                w.write_message(f"/{v}/lidar", examples.lidar_scan(v, seq=seq, n_points=400, stamp_ns=seq * 10**8))
    with open(p, "rb") as f:
        summary = make_reader(f).get_summary()
    car2 = next(cid for cid, ch in summary.channels.items() if ch.topic == "/Car2/lidar")
    chunks = summary.chunk_indexes
    k = next(i for i, c in enumerate(chunks) if car2 in c.message_index_offsets)
    data = bytearray(p.read_bytes())
    c = chunks[k]
    data[c.chunk_start_offset + c.chunk_length - 200] ^= 0x5A
    (tmp_path / "flipped.mcap").write_bytes(bytes(data))
    from runtime.bag import recover_bag
    r = recover_bag(tmp_path / "flipped.mcap", tmp_path / "back.mcap")
    back = bag_info(tmp_path / "back.mcap")
    assert r["bad_chunks"] == 1 and back["topics"]["/Car2/lidar"]["count"] > 50
    assert back["messages"] > bag_info(p)["messages"] - 40   # only the damaged chunk's messages are gone


def test_recover_onto_a_full_disk_names_the_output_and_leaves_nothing(tmp_path, monkeypatch):
    """Review, nineteenth session: `bag recover` on a full disk (its default output sits beside the bag) ended
    in "No space left on device" naming no file, and left an empty output."""
    import errno

    from runtime import bag
    cut = tmp_path / "cut.mcap"
    data = _write(tmp_path / "full.mcap", frames=50, n_points=400, chunk_size=1 << 14).read_bytes()
    cut.write_bytes(data[:len(data) * 3 // 5])

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(bag.BagWriter, "write", full)
    with pytest.raises(BagError, match=r"cannot write .*out\.mcap: No space left on device; nothing was written"):
        bag.recover_bag(cut, tmp_path / "out.mcap")
    assert not (tmp_path / "out.mcap").exists()


def test_a_recorder_that_fails_before_writing_anything_names_its_file_and_leaves_none(tmp_path, monkeypatch):
    """Review, nineteenth session: on a full disk the recorder exited with "No space left on device" naming no
    file, and each respawn left another empty rec-N.mcap."""
    import errno

    import nodes.recorder as rec

    class FullDiskNode:
        def __init__(self, *a, **k):
            self.counters, self.master_uri, self.keep_raw, self.subs = {}, "tcp://127.0.0.1:1", False, {}

        def timer(self, *a):
            pass

        def poll(self, timeout_s):
            raise OSError(errno.ENOSPC, "No space left on device")

        def close(self):
            pass
    monkeypatch.setattr(rec, "Node", FullDiskNode)
    monkeypatch.setattr(rec.master, "request", lambda *a, **k: None)
    out = tmp_path / "rec.mcap"
    with pytest.raises(OSError) as info:
        rec.main({"output": str(out)}, {}, "recorder", lambda: False)
    assert info.value.filename == str(out) and info.value.errno == errno.ENOSPC
    assert list(tmp_path.iterdir()) == []


def test_a_bag_removed_while_being_written_is_written_back_whole(tmp_path):
    """A fault probe (22nd session): `rm -rf` of the recording's folder mid-run, and the recorder went on into
    the unlinked file and ended with "wrote 2865 messages to bags/sub/r.mcap", rc 0, leaving nothing."""
    from msgs import examples
    from runtime.bag import BagWriter
    d = tmp_path / "sub"
    out = d / "r.mcap"
    w = BagWriter(out, compression="none", chunk_size=1 << 12)
    for k in range(40):
        w.write_message("/Car1/lidar", examples.lidar_scan("Car1", seq=k, n_points=50, stamp_ns=(k + 1) * 10**8))
    w.flush()
    assert w.keep_linked() is None          # nothing wrong yet
    import shutil
    shutil.rmtree(d)
    assert w.gone()
    assert w.keep_linked() == out and out.is_file()
    for k in range(40, 60):
        w.write_message("/Car1/lidar", examples.lidar_scan("Car1", seq=k, n_points=50, stamp_ns=(k + 1) * 10**8))
    w.close()
    assert [msgs.decode(m.payload).header.seq for m in read_bag(out)] == list(range(60))
    # replaced by another file: written beside it, the other left alone
    w = BagWriter(out.with_name("s.mcap"), compression="none")
    w.write_message("/Car1/lidar", examples.lidar_scan("Car1", seq=0, n_points=5, stamp_ns=10**8))
    w.flush()
    w.path.unlink()
    w.path.write_bytes(b"someone else's")
    moved = w.keep_linked()
    w.close()
    assert moved.name == "s.rescued.mcap" and w.path == moved
    assert (d / "s.mcap").read_bytes() == b"someone else's" and bag_info(moved)["messages"] == 1


def test_a_write_back_that_fails_leaves_nothing_half_written_and_the_bag_goes_on(tmp_path, monkeypatch):
    """Review (22nd session): a copy that failed (a full disk) left a partial file at the path, an open
    descriptor, and, in the recorder, ended the recording; now the bag goes on in its old file."""
    import errno
    import shutil

    from msgs import examples
    from runtime import bag as bag_mod
    out = tmp_path / "sub" / "r.mcap"
    w = bag_mod.BagWriter(out, compression="none")
    w.write_message("/Car1/lidar", examples.lidar_scan("Car1", seq=0, n_points=50, stamp_ns=10**8))
    w.flush()
    shutil.rmtree(out.parent)
    real = os.pread

    def full(fd, n, off):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(bag_mod.os, "pread", full)
    with pytest.raises(OSError):
        w.keep_linked()
    assert not out.exists() and list(out.parent.iterdir()) == []   # no partial file
    monkeypatch.setattr(bag_mod.os, "pread", real)
    w.write_message("/Car1/lidar", examples.lidar_scan("Car1", seq=1, n_points=50, stamp_ns=2 * 10**8))
    assert w.keep_linked() == out           # the next try works, with both messages
    w.close()
    assert w.gone() is False and bag_info(out)["messages"] == 2


def test_a_stopped_node_ends_at_once_and_loses_neither_its_bag_nor_its_last_log_line(tmp_path, bus):
    """A README probe (22nd session): on a loaded machine Ctrl-C SIGKILLed scar and the channel workers every
    time, as the interpreter's teardown (numba, numpy, ONNX Runtime) took 0.5-0.9 s past the node's own stop.
    A node process now ends right after its work (runtime.runner._exit_now): its files closed, its logs flushed."""
    out = tmp_path / "r.mcap"
    rec, src = _record_synthetic(bus, out, "vehicles:=[Car1]", "rate_hz:=20", "n_points:=500")
    time.sleep(3.0)
    rec.send_signal(signal.SIGTERM)
    text, _ = rec.communicate(timeout=10)
    assert rec.returncode == 0, text
    assert "wrote" in text.splitlines()[-1] and bag_info(out)["messages"] > 10, text


def test_a_recorder_whose_bag_has_holes_says_so(tmp_path, bus):
    """Messages the bus drops before the recorder reads them (a recorder that stalls: a slow disk, a paused
    process; ZeroMQ's high-water marks then drop the newest) leave holes in the bag that the recorder counted
    (`dropped` in `somv2v topic list`, from the seq gaps) but never said: its last line was "wrote N messages to BAG
    (0 skipped)", so once it had exited nothing told that the bag is incomplete (a bag review: a recorder
    SIGSTOPped 30 s with 3 x 50 Hz scans lost 1565 of 5307 messages)."""
    out = tmp_path / "rec.mcap"
    rec, src = _record_synthetic(bus, out, "vehicles:=[Car1,Car2,Car3]", "rate_hz:=1000", "n_points:=10")
    time.sleep(3)
    rec.send_signal(signal.SIGSTOP)   # a stalled recorder: the bus queues, then drops
    try:
        time.sleep(6)
    finally:
        rec.send_signal(signal.SIGCONT)
    time.sleep(3)
    stop_process(src, 5)
    rec.send_signal(signal.SIGINT)
    log = rec.communicate(timeout=20)[0]
    holes = 0
    for topic in ("/Car1/lidar", "/Car2/lidar", "/Car3/lidar"):
        seqs = sorted(msgs.decode(m.payload).header.seq for m in read_bag(out, [topic]))
        holes += seqs[-1] - seqs[0] + 1 - len(set(seqs))
    assert holes > 0, "the stall lost nothing: no drop to report (make the stall longer)"
    text = log.replace(str(tmp_path), "TMP")   # the pytest path has words of its own
    said = re.search(r"\b(dropped|lost|missing)\b\D{0,40}\d+|\d+\D{0,40}\b(dropped|lost|missing)\b", text)
    assert said, f"{holes} messages missing from the bag, and the recorder's log says nothing:\n{log[-600:]}"
