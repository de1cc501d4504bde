"""Velodyne PCAP captures through `velodyne-decoder` (one sweep per revolution).

A PCAP has no poses: they come from a pose table (the folder format's, matched by time:
columns t or stamp_ns required) or, for a parked sensor, one fixed pose.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import LogFormatError, need
from .folder import read_pose_table
from .frames import pose_matrix
from .timeline import Loader, PoseTrack, SensorFrame, attach_poses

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
