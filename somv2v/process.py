"""What a process of somv2v asks of the OS for itself (no transport here: the nodes' runner and the dataset
build's pool workers both use it)."""
from __future__ import annotations

import signal


def die_with_parent() -> None:
    """Linux: SIGTERM this process when its parent dies (PR_SET_PDEATHSIG), so a node or a build worker does not
    outlive a launcher or a driver that was killed; elsewhere nothing."""
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
