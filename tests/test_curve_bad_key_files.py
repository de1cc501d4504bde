"""Review of the ops CLI: broken public key files in SOMV2V_CURVE_KEYS.

1. A master.key that is not a certificate: curve.load reads it with zmq.auth.load_certificate unguarded, so every
   command (`node list`, `topic list`, `launch`, every node) ends in a ValueError traceback; a broken NAME.key_secret
   is one line ("not a ZeroMQ certificate").
2. One unreadable *.key among the allowed peers: zmq.auth's configure_curve logs "Failed to load CURVE certs" and keeps
   no allow-list, so the master (and every publisher's ZAP handler) refuses every peer, the allowed ones too, while the
   master says "master at ... with CURVE" and runs on; every tool says "no master answers". Expected: one line naming
   the file at start (as for a broken key_secret), or the valid keys admitted.
"""
import threading
import time

import pytest

from runtime import curve, master
from runtime.graph import free_port
from tests.test_bad_input_cli import one_line_error


@pytest.fixture
def keys(tmp_path, monkeypatch):
    d = tmp_path / "keys"
    curve.generate(d, ["hostA"])
    monkeypatch.setenv("SOMV2V_CURVE_KEYS", str(d))
    monkeypatch.setenv("SOMV2V_CURVE_NAME", "hostA")
    monkeypatch.setenv("SOMV2V_MASTER_URI", f"tcp://127.0.0.1:{free_port()}")
    return d


def test_a_master_key_that_is_not_a_certificate_is_one_line(keys, capsys):
    (keys / "master.key").write_text("not a certificate\n")
    one_line_error(capsys, ["node", "list"], "master.key")


def test_a_broken_peer_key_does_not_lock_out_the_allowed_peers(keys):
    (keys / "junk.key").write_text("not a certificate\n")
    uri = f"tcp://127.0.0.1:{free_port()}"
    stop, failed = threading.Event(), []

    def run():
        try:
            master.serve(uri, stop.is_set)
        except Exception as exc:   # refusing to start, with a reason, is a fine outcome too
            failed.append(exc)
    th = threading.Thread(target=run, daemon=True)
    th.start()
    try:
        end, answered = time.monotonic() + 5, False
        while time.monotonic() < end and not failed and not answered:
            answered = master.is_running(uri, 300)
        assert failed or answered, "the master runs with CURVE but answers no one, hostA's listed key included"
        if failed:
            assert "junk.key" in str(failed[0]), failed
    finally:
        stop.set()
        th.join(5)
