"""Review (bag faults): `somv2v bag recover` interrupted with Ctrl-C leaves a finished, valid-looking bag under
the output name that holds only part of what it would recover, and says nothing (exit code 130, no line).

runtime.bag.recover_bag writes straight into the output through ``with BagWriter(dst)``; the KeyboardInterrupt
runs BagWriter.__exit__, which finishes the file (summary, footer), and runtime.cli returns 130 in silence.
Reproduced by hand: a SIGINT 1 s into the recovery of a 120 MB killed bag left a readable r.mcap with 624 of
the 648 messages; `bag info` shows it as a normal bag, and a second `bag recover` refuses because it exists.
`bag sim` (cli_bag._sim) handles the same case: "interrupted; OUTPUT not written", nothing under the name."""
import pytest

from msgs import examples
from runtime import bag
from runtime.bag import BagWriter

pytestmark = pytest.mark.timeout(30)


def test_an_interrupted_recover_leaves_no_partial_bag_under_the_output_name(tmp_path, monkeypatch, capsys):
    src = tmp_path / "killed.mcap"
    with BagWriter(src, chunk_size=1 << 12) as w:
        for seq in range(200):
            w.write_message("/Car1/lidar", examples.lidar_scan("Car1", seq=seq, n_points=50,
                                                                stamp_ns=10**18 + seq * 100_000_000))
    data = src.read_bytes()
    src.write_bytes(data[: len(data) * 9 // 10])   # a killed recording: no summary

    real_write, n = bag.BagWriter.write, {"k": 0}

    def write(self, *a, **k):
        n["k"] += 1
        if n["k"] == 50:          # Ctrl-C a quarter of the way through
            raise KeyboardInterrupt
        return real_write(self, *a, **k)
    monkeypatch.setattr(bag.BagWriter, "write", write)
    from runtime.cli import main
    out = tmp_path / "back.mcap"
    rc = main(["bag", "recover", str(src), "-o", str(out)])
    assert rc == 130
    if out.exists():
        info = bag.bag_info(out)   # readable: finished by BagWriter.__exit__
        pytest.fail(f"an interrupted recover left {out.name} as a finished bag of {info['messages']} messages "
                    f"(of ~180), exit {rc}, saying: {capsys.readouterr().err!r}")
