"""Velodyne PCAP captures through `velodyne-decoder` (one sweep per revolution).

A PCAP has no poses: they come from a pose table (the folder format's, matched by time:
columns t or stamp_ns required) or, for a parked sensor, one fixed pose.
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from .errors import LogFormatError, need
from .folder import read_pose_table
from .frames import pose_matrix
from .timeline import Loader, PoseTrack, SensorFrame, attach_poses

log = logging.getLogger("somv2v.io")

MODELS = ("VLP16", "PuckLite", "PuckHiRes", "HDL32E", "VLP32A", "VLP32B", "VLP32C", "VLS128", "AlphaPrime")


class PcapLoader(Loader):
    def __init__(self, path, cfg, model):
        self.path, self.cfg, self.model = path, cfg, model

    def sweeps(self):
        import velodyne_decoder as vd
        try:
            for i, (stamp, pts) in enumerate(vd.read_pcap(str(self.path), self.cfg)):
                xyz = np.ascontiguousarray(np.asarray(pts)[:, :3], np.float32)
                t = getattr(stamp, "device", None) or getattr(stamp, "host", stamp)   # velodyne-decoder 3: TimePair
                yield i, int(round(float(t) * 1e9)), xyz[np.isfinite(xyz).all(1)]
        except Exception as exc:
            raise LogFormatError(f"{self.path}: not a readable Velodyne {self.model} capture "
                                 f"({type(exc).__name__}: {exc})") from None

    def stream(self, keys):
        want = set(keys)
        for i, _, pts in self.sweeps():
            if i in want:
                yield i, pts


DATA_PORT, DATA_BYTES = 2368, 1206   # a Velodyne data packet: UDP to port 2368, 1206 bytes of payload


def short_packets(path: Path) -> tuple[int, int]:
    """(data packets shorter than a Velodyne data packet, data packets) of a classic libpcap file; (0, 0) for
    another format (pcapng). The decoder skips such a packet (cut by the capture's snap length, or damaged), so
    its points are missing from their sweep, silently: 768 points a sweep in a logs review (31st session)."""
    import struct
    with open(path, "rb") as f:
        head = f.read(24)
        endian = {b"\xd4\xc3\xb2\xa1": "<", b"\x4d\x3c\xb2\xa1": "<",
                  b"\xa1\xb2\xc3\xd4": ">", b"\xa1\xb2\x3c\x4d": ">"}.get(head[:4])
        if len(head) < 24 or endian is None:
            return 0, 0
        short = n = 0
        while len(rec := f.read(16)) == 16:
            incl, orig = struct.unpack(endian + "II", rec[8:])
            pkt = f.read(incl)
            o = 14 + 4 * (pkt[12:14] == b"\x81\x00")              # Ethernet, an 802.1Q tag
            if pkt[o - 2:o] != b"\x08\x00" or len(pkt) < o + 20 or pkt[o + 9] != 17:
                continue                                          # not IPv4 / UDP
            u = o + 4 * (pkt[o] & 0x0F)
            if len(pkt) < u + 4 or struct.unpack(">H", pkt[u + 2:u + 4])[0] != DATA_PORT:
                continue
            n += 1
            short += incl < orig or len(pkt) - u - 8 < DATA_BYTES
        return short, n


def read(path, model: str = "VLP16", poses=None, fixed_pose=None, mount=None) -> list[SensorFrame]:
    vd = need("velodyne_decoder", "Velodyne PCAP import")
    p = Path(path)
    if not p.is_file():
        raise LogFormatError(f"{p}: no such PCAP file")
    if model not in MODELS:
        raise LogFormatError(f"Velodyne model {model!r}: use one of {', '.join(MODELS)}")
    m = getattr(vd.Model, model)
    cfg = vd.Config(model=m, calibration=vd.Calibration.default_calibs.get(m))
    loader = PcapLoader(p, cfg, model)
    frames, sizes = [], []
    for i, stamp, pts in loader.sweeps():   # first pass: stamps and sizes only; points are read again if kept
        frames.append(SensorFrame(stamp, None, source=str(p), loader=loader, key=i))
        sizes.append(len(pts))
    if not frames:
        raise LogFormatError(f"{p}: no Velodyne {model} sweeps in the capture")
    short, n = short_packets(p)
    if short:
        log.warning("%s: %d of %d data packets are shorter than a Velodyne packet (cut by the capture's snap length, "
                    "or damaged) and are skipped: their points are missing from their sweeps (capture whole "
                    "packets: `tcpdump -s 0`)", p, short, n)
    # the decoder flushes the capture's last, unfinished revolution too: it is not a sweep
    if len(frames) > 2 and sizes[-1] < 0.9 * np.median(sizes[:-1]):
        frames.pop()
    if poses:
        cols = read_pose_table(poses)
        if "t" not in cols and "stamp_ns" not in cols:
            raise LogFormatError(f"{poses}: a PCAP's pose table needs a time column (t or stamp_ns)")
        st = cols["stamp_ns"].astype(np.int64) if "stamp_ns" in cols else np.round(cols["t"] * 1e9).astype(np.int64)
        n = len(st)
        if "yaw" in cols:
            P = [pose_matrix((cols["x"][i], cols["y"][i], cols["z"][i]),
                             rpy=(cols.get("roll", np.zeros(n))[i], cols.get("pitch", np.zeros(n))[i], cols["yaw"][i]))
                 for i in range(n)]
        else:
            P = [pose_matrix((cols["x"][i], cols["y"][i], cols["z"][i]),
                             (cols["qx"][i], cols["qy"][i], cols["qz"][i], cols["qw"][i])) for i in range(n)]
        attach_poses(frames, PoseTrack(st, np.array(P), name=str(poses)), mount)
    elif fixed_pose is not None:
        for f in frames:
            f.pose, f.velocity = fixed_pose.copy(), np.zeros(3)
    else:
        raise LogFormatError(f"{p}: a PCAP has no poses: give --poses FILE or --pose X,Y,Z,YAW")
    return frames
