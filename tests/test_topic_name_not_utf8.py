"""Review of the ops CLI: a topic name that is not UTF-8 on the command line.

A shell argument with a byte that is not UTF-8 (`somv2v topic hz $'/\\xff'`) reaches Python as a surrogate
('/\\udcff'); Node.subscribe encodes it for ZeroMQ (`topic.encode()`) and `hz` / `echo` end in a UnicodeEncodeError
traceback (runtime/cli.py catches UnicodeDecodeError only). `topic info` of the same name is one line. Expected: one
line (no topic can have that name) or the plain "no publisher" / "no message", no traceback.
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("argv", [[b"topic", b"hz", b"/\xff", b"--duration", b"0.3"],
                                  [b"topic", b"echo", b"/\xff", b"--timeout", b"0.3"]], ids=["hz", "echo"])
def test_a_topic_name_that_is_not_utf8_is_one_line(bus, argv):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.run([sys.executable.encode(), b"-m", b"runtime.cli", *argv], cwd=ROOT, env=env,
                       capture_output=True, timeout=25)
    err = p.stderr.decode(errors="replace")
    assert "Traceback" not in err and p.returncode in (0, 1, 2), (p.returncode, err)
