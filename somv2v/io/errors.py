"""The one error of the importers and exporters: the message names the file, topic or field."""
from somv2v.errors import SomError


class LogFormatError(SomError):
    """A log that cannot be imported: unknown field layout, missing pose, absent topic, unreadable file."""


# top-level module -> (its pip name, the extra that installs it): the hint named `.[io]` for foxglove too, which
# is in `view` (and whose pip name is foxglove-sdk; a README probe, 22nd session)
_EXTRAS = {"foxglove": ("foxglove-sdk", "view"), "websockets": ("websockets", "view"), "rosbags": ("rosbags", "io"),
           "pypcd4": ("pypcd4", "io"), "plyfile": ("plyfile", "io"), "velodyne_decoder": ("velodyne-decoder", "io"),
           "dpkt": ("dpkt", "io")}


def need(module: str, fmt: str):
    """Import an optional library of the `io`/`view` extras, or stop with one line naming it and its extra."""
    import importlib
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        top = module.split(".")[0]
        pip, extra = _EXTRAS.get(top, (top, "io"))
        raise LogFormatError(f"{fmt} needs the python package {pip!r}, of the `{extra}` extra (bash scripts/setup.sh "
                             f"{extra}, or pip install -e '.[{extra}]'): {exc}") from None


MAX_STAMP_S = 9.2e9   # a log's times in seconds: the int64 nanoseconds of a bag's stamps reach 9.22e9 s


def read_text(path) -> str:
    """A log's text file, or LogFormatError naming it when it is not text (UnicodeDecodeError named no file)."""
    from pathlib import Path
    try:
        return Path(path).read_text()
    except UnicodeDecodeError:
        raise LogFormatError(f"{path}: not a text file") from None


def first_bad_time(secs):
    """Index of the first time (s) that is not finite or lies outside 0..MAX_STAMP_S, else None: NaN, inf or
    1e300 cast to int64 nanoseconds became INT64_MIN and hung the frame clock (review, eighteenth session)."""
    import numpy as np
    secs = np.asarray(secs, float)
    bad = np.flatnonzero(~(np.isfinite(secs) & (secs >= 0) & (secs < MAX_STAMP_S)))
    return int(bad[0]) if bad.size else None


def shared_stamps(stamps) -> int:
    """How many of ``stamps`` repeat another, when they are at least half of them (a log whose header stamps
    were never set), else 0."""
    n = len(stamps)
    n_same = n - len(set(int(t) for t in stamps))
    return n_same if n > 1 and n_same * 2 >= n else 0
