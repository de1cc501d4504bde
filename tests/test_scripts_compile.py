"""Every benchmark and script is at least valid Python: they are documented commands, and most are not
run by CI (they need a dataset, minutes or an extra), so a syntax error would otherwise wait for a user
(benchmarks/diffuse_patch_size.py carried one for days)."""
import py_compile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FILES = sorted(p for d in ("benchmarks", "scripts") for p in (ROOT / d).glob("*.py"))


def test_there_are_scripts_to_check():
    assert len(FILES) > 20


@pytest.mark.parametrize("path", FILES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_compiles(path, tmp_path):
    py_compile.compile(str(path), cfile=str(tmp_path / "x.pyc"), doraise=True)
