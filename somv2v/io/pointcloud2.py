"""sensor_msgs/PointCloud2 <-> numpy, vectorised from the PointField offsets (never point by point).

Any field layout works as long as x, y and z are there with a numeric type: padding, extra
fields (intensity, ring, time, ...), big-endian data and row padding (row_step > width *
point_step) are read through one numpy structured dtype over the buffer.
"""
from __future__ import annotations

import numpy as np

from .errors import LogFormatError

# sensor_msgs/PointField datatypes
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)
_DTYPES = {INT8: "i1", UINT8: "u1", INT16: "i2", UINT16: "u2", INT32: "i4", UINT32: "u4", FLOAT32: "f4", FLOAT64: "f8"}


def _get(o, name):
    return o[name] if isinstance(o, dict) else getattr(o, name)


def xyz(msg, where: str = "PointCloud2") -> np.ndarray:
    """float32 [N, 3] of the finite points of a PointCloud2 (a rosbags message or a dict of its fields)."""
    if int(_get(msg, "width")) * int(_get(msg, "height")) == 0:
        # before the layout: a driver's default-constructed empty cloud has no fields at all, and one such
        # message stopped the whole import (a logs review, 31st session); it is an empty scan, as with fields
        return np.zeros((0, 3), np.float32)
    fields = {_get(f, "name"): f for f in _get(msg, "fields")}
    missing = [c for c in "xyz" if c not in fields]
    if missing:
        raise LogFormatError(f"{where}: no field {'/'.join(missing)} in the PointCloud2 layout "
                             f"(fields: {', '.join(fields) or 'none'})")
    endian = ">" if _get(msg, "is_bigendian") else "<"
    names, formats, offsets = [], [], []
    for c in "xyz":
        f = fields[c]
        dt = int(_get(f, "datatype"))
        if dt not in _DTYPES or int(_get(f, "count")) not in (0, 1):
            raise LogFormatError(f"{where}: field {c} has datatype {dt} count {_get(f, 'count')}; "
                                 "need one numeric value")
        names.append(c)
        formats.append(endian + _DTYPES[dt])
        offsets.append(int(_get(f, "offset")))
    spans = sorted((o, o + np.dtype(f).itemsize, c) for o, f, c in zip(offsets, formats, names))
    for (_, end, a), (start, _, b) in zip(spans, spans[1:]):
        if start < end:   # e.g. float64 x, y, z 4 bytes apart: numpy would read overlapping garbage
            raise LogFormatError(f"{where}: fields {a} and {b} overlap in the PointCloud2 layout "
                                 f"({a} ends at byte {end}, {b} starts at {start})")
    step, width, height = int(_get(msg, "point_step")), int(_get(msg, "width")), int(_get(msg, "height"))
    row_step = int(_get(msg, "row_step")) or width * step
    data = _get(msg, "data")
    buf = np.frombuffer(memoryview(data).cast("B") if not isinstance(data, np.ndarray) else data.view(np.uint8),
                        np.uint8)
    if step <= 0 or max(o + np.dtype(f).itemsize for o, f in zip(offsets, formats)) > step \
            or row_step < width * step or len(buf) < row_step * (height - 1) + width * step:
        raise LogFormatError(f"{where}: inconsistent PointCloud2 layout (point_step {step}, row_step {row_step}, "
                             f"{width}x{height} points, {len(buf)} bytes)")
    n_bytes = row_step * (height - 1) + width * step
    if height > 1 and row_step != width * step:   # padded rows: drop the padding first
        buf = np.ascontiguousarray(np.lib.stride_tricks.as_strided(buf, (height, width * step), (row_step, 1))).ravel()
    else:
        buf = buf[:n_bytes]
    n = width * height
    if formats == [endian + "f4"] * 3 and offsets[1] == offsets[0] + 4 and offsets[2] == offsets[0] + 8 \
            and step % 4 == 0 and offsets[0] % 4 == 0:
        # the common case (x, y, z float32 side by side): one strided copy out of a float32 view
        f = np.frombuffer(buf, endian + "f4", count=n * step // 4).reshape(n, step // 4)
        j = offsets[0] // 4
        out = np.ascontiguousarray(f[:, j:j + 3], dtype=np.float32)
    else:
        dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
        a = np.frombuffer(buf, dtype, count=n)
        out = np.empty((n, 3), np.float32)
        out[:, 0], out[:, 1], out[:, 2] = a["x"], a["y"], a["z"]
    # one pass to find non-finite points (a sum is non-finite iff a coordinate is); dense clouds skip the copy
    ok = np.isfinite(out[:, 0] + out[:, 1] + out[:, 2])
    return out if ok.all() else out[ok]

def fields_xyz(extra: dict | None = None):
    """[(name, offset, datatype, count)] for float32 x, y, z then the extra {name: numpy dtype} fields."""
    out, off = [("x", 0, FLOAT32, 1), ("y", 4, FLOAT32, 1), ("z", 8, FLOAT32, 1)], 12
    rev = {v: k for k, v in _DTYPES.items()}
    for name, dt in (extra or {}).items():
        dt = np.dtype(dt)
        out.append((name, off, rev[dt.str.lstrip("<>|=")], 1))
        off += dt.itemsize
    return out, off


def pack_xyz(points: np.ndarray, extra: dict | None = None) -> tuple[list, int, bytes]:
    """(fields, point_step, data) of a float32 x, y, z (+ extra columns {name: array}) PointCloud2."""
    pts = np.asarray(points, np.float32)
    fields, step = fields_xyz({k: np.asarray(v).dtype for k, v in (extra or {}).items()})
    dtype = np.dtype({"names": [f[0] for f in fields],
                      "formats": ["<f4"] * 3 + [np.asarray(v).dtype.newbyteorder("<") for v in (extra or {}).values()],
                      "offsets": [f[1] for f in fields], "itemsize": step})
    rec = np.zeros(len(pts), dtype)
    rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    for k, v in (extra or {}).items():
        rec[k] = v
    return fields, step, rec.tobytes()
