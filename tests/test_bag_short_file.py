"""Review (bag faults): a bag file shorter than the 8-byte MCAP magic (a text file "hello\\n", a recording cut
off after a few bytes) makes `somv2v bag info` and `somv2v bag play` end in a traceback (struct.error from
mcap's read_magic, which runtime/bag.py does not catch), not the one-line "not a readable MCAP file" error
that a zero-byte file or a longer non-MCAP file gets."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from runtime.bag import BagError, bag_info, bag_topics, iter_bag

pytestmark = pytest.mark.timeout(30)
ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("content", [b"hello\n", b"\x89MCAP", b"x"])
def test_a_short_non_mcap_file_is_a_bag_error(tmp_path, content):
    p = tmp_path / "short.mcap"
    p.write_bytes(content)
    for read in (bag_info, bag_topics, lambda path: list(iter_bag(path))):
        with pytest.raises(BagError, match="not a readable MCAP file"):
            read(p)


@pytest.mark.parametrize("cmd", ["info", "play"])
def test_bag_info_and_play_of_a_short_file_say_one_line(tmp_path, cmd):
    p = tmp_path / "short.mcap"
    p.write_bytes(b"hello\n")
    env = dict(os.environ, SOMV2V_MASTER_URI="tcp://127.0.0.1:1")   # never reached: the file is refused first
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "bag", cmd, str(p)], capture_output=True, text=True,
                       cwd=ROOT, timeout=25, env=env)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
