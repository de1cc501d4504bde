"""Which row of a log's tables belongs to which sweep file.

A folder of sweeps is paired with its pose rows by file name order, and that order has to be the one people
write: `2.pcd` before `10.pcd` (a client probe, 21st session: with unpadded names `10.pcd` sorted third and took
the third row's pose and time, and the import said nothing). KITTI names each file by its row (0000000123.bin
is row 123 of timestamps.txt and of the poses): pairing by that number, not by position, keeps one missing file
from shifting every later sweep onto its neighbour's pose.
"""
from __future__ import annotations

import re
from decimal import Decimal
from pathlib import Path

from .errors import LogFormatError

_CHUNKS = re.compile(r"(\d+(?:\.\d+)?)")


def natural_key(path) -> tuple:
    """Sort key of a file name with its numbers compared as numbers: `2.pcd` < `10.pcd`, and a decimal time as a
    decimal (`1700000000.5.pcd` < `1700000000.25.pcd` is wrong; review); padded names sort as before."""
    name = Path(path).name
    return tuple((0, Decimal(c), c) if c[0].isdigit() else (1, c.lower(), c) for c in _CHUNKS.split(name) if c)


def natural_sorted(paths) -> list[Path]:
    return sorted(paths, key=natural_key)


def kitti_rows(files, n_rows: int, table) -> list[int]:
    """The row of ``table`` (with ``n_rows`` rows) of each KITTI file: the number its name is."""
    out = []
    for f in files:
        stem = Path(f).stem
        if not stem.isdigit():
            raise LogFormatError(f"{f}: not a KITTI frame name (the row number, e.g. {'0' * 10}{Path(f).suffix})")
        i = int(stem)
        if i >= n_rows:
            raise LogFormatError(f"{f}: frame {i}, but {table} has {n_rows} rows (a missing row)")
        out.append(i)
    return out
