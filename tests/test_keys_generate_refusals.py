"""Review of the ops CLI: `somv2v keys generate` in a directory that already holds keys.

1. `keys generate DIR hostC hostA` with hostA's pair there: exit 2 "hostA.key_secret exists; not overwriting it", yet
   hostC's pair (and a master pair, when the directory has none) was written: the refusal is checked name by name
   while writing (runtime/curve.generate says "every name checked before anything is written").
2. The documented multi-host setup gives host B "the directory with all the public .key files and its own
   .key_secret". `keys generate DIR hostD` there (a new pair on host B) sees no master.key_secret and makes a master
   pair: the distributed master.key is replaced without a word, and host B then fails every CURVE handshake with the
   real master ("no master answers"). A public NAME.key is overwritten likewise.
"""
import shutil

from runtime import curve
from runtime.cli import main as cli_main


def test_a_refused_generate_writes_nothing(tmp_path, capsys):
    d = tmp_path / "keys"
    curve.generate(d, ["hostA"])
    before = sorted(p.name for p in d.iterdir())
    rc = cli_main(["keys", "generate", str(d), "hostC", "hostA"])
    err = capsys.readouterr().err
    assert rc == 2 and "hostA.key_secret exists" in err, err
    assert sorted(p.name for p in d.iterdir()) == before   # hostC.key / hostC.key_secret were written


def test_generate_on_a_host_keeps_the_distributed_master_public_key(tmp_path, capsys):
    a, b = tmp_path / "hostA", tmp_path / "hostB"
    curve.generate(a, ["hostA", "hostB"])
    b.mkdir()
    for p in a.glob("*.key"):          # what host B is given: every public key (and, here, not yet its own pair)
        shutil.copy(p, b / p.name)
    master_key = (b / "master.key").read_bytes()
    host_a_key = (b / "hostA.key").read_bytes()
    rc = cli_main(["keys", "generate", str(b), "hostD"])
    capsys.readouterr()
    assert (b / "hostA.key").read_bytes() == host_a_key
    assert (b / "master.key").read_bytes() == master_key, (rc, sorted(p.name for p in b.iterdir()))
