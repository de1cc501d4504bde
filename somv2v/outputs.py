"""Output files a command writes after its work, checked before that work starts.

`somv2v train --export DIR` trained for an hour and then failed on the directory; `bench --json DIR` ran
every benchmark first (a probe, twentieth session). A path is refused in one line when it is a directory or a
device, when a part of its folder is a file, or when its folder cannot be written.
"""
from __future__ import annotations

import os
from pathlib import Path

from somv2v.errors import SomError


def check_output_file(path, flag: str, example: str = ".json") -> Path:
    """``path`` as a Path, or a SomError naming ``flag`` when the file could not be written there later.
    Nothing is created: the command makes the folder when it writes (as before)."""
    p = Path(path)
    if p.is_dir():
        raise SomError(f"{flag} {p}: is a directory; give a file name, e.g. {p / ('out' + (p.suffix or example))}")
    if p.exists() and not p.is_file():
        raise SomError(f"{flag} {p}: exists and is not a regular file (a device or a pipe): give a file path")
    folder = _first_existing_folder(p, p.absolute().parent, flag)
    target = p if p.exists() else folder
    if not os.access(target, os.W_OK):
        raise SomError(f"{flag} {p}: {target} is not writable")
    return p


def _first_existing_folder(p: Path, folder: Path, flag: str) -> Path:
    """The first part of ``folder`` that exists: it must be a folder, to make the rest in (SomError naming ``flag``
    and ``p`` otherwise)."""
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir():
        raise SomError(f"{flag} {p}: {folder} is a file, not a folder")
    return folder


def check_output_dir(path, flag: str) -> Path:
    """``path`` as a Path, or a SomError naming ``flag`` when a folder could not be made or written there later:
    it is a file, a part of it is a file, or the first folder that exists is not writable. `evaluate --figures
    FILE/x` and `channel validate --out FILE/x` failed so after their whole run (a review)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise SomError(f"{flag} {p}: is a file, not a folder; give a folder")
    folder = _first_existing_folder(p, p.absolute(), flag)
    if not os.access(folder, os.W_OK):
        raise SomError(f"{flag} {p}: {folder} is not writable")
    return p


def refuse_input(out, flag: str, *inputs) -> None:
    """SomError when writing ``out`` would replace something the command reads: one of ``inputs`` itself, or a file
    already inside an input folder (a dataset's manifest or shards). `export --out` of the checkpoint it read turned
    the checkpoint into ONNX, and `evaluate --json` / `channel fit --out` of a dataset's manifest.json broke the
    dataset, each with rc 0 (a CLI probe, 23rd session); the bag commands already refused it."""
    o = Path(out).resolve()
    for given in inputs:
        if given is None:
            continue
        i = Path(given).resolve()
        if o == i:
            raise SomError(f"{flag} {out}: is the input {given}; give another file name")
        if i.is_dir() and o.is_relative_to(i) and o.exists():
            raise SomError(f"{flag} {out}: is a file of the input folder {given} (the command reads it); "
                           f"give a path outside it")


def _finite_or_none(o):
    """o with every non-finite float (NaN, inf) as None, recursively; numpy scalars and arrays as Python values."""
    import math

    import numpy as np
    if isinstance(o, dict):
        return {k: _finite_or_none(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite_or_none(v) for v in o]
    if isinstance(o, np.ndarray):
        return _finite_or_none(o.tolist())
    if isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def strict_json(obj, indent: int = 1) -> str:
    """JSON that every reader takes: NaN and infinities as null (json.dumps writes the tokens NaN / Infinity,
    which are not JSON)."""
    import json
    return json.dumps(_finite_or_none(obj), indent=indent, allow_nan=False, default=float)
