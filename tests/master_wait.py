"""One wait for a master to answer, for the tests that start one (in a thread or a process)."""
import time

from runtime import master


def wait_for_master(uri, timeout_s: float = 10.0, proc=None, log=lambda: "") -> None:
    """Return once the master at ``uri`` answers; AssertionError after ``timeout_s``, or as soon as ``proc``
    (the process that should serve it, if given) has exited. ``log()``: text the failure shows (a process's log)."""
    end = time.monotonic() + timeout_s
    while not master.is_running(uri, 200):
        assert proc is None or proc.poll() is None, f"the master's process exited with {proc.returncode} {log()}"
        assert time.monotonic() < end, f"no master at {uri} after {timeout_s} s {log()}"
