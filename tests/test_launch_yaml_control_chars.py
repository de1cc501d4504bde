"""Review (launch area): a launch file holding a control character (a NUL, a stray ESC from a terminal paste) is
refused in two lines, not one: parse_launch prints str(exc) of PyYAML's ReaderError, which has no `problem`
attribute and ends with '\\n  in "<unicode string>", position N'.

    printf 'name: a\\x00b\\n' > nul.yaml; somv2v launch nul.yaml
    somv2v launch: launch file nul.yaml: not valid YAML: unacceptable character #x0000: control characters are not allowed
      in "<unicode string>", position 7

docs/streaming.md: "A malformed launch file is a one-line error naming the file and the field." (the scenario
loader takes the first line of the same error; runtime/launch_file.py parse_launch does not.)
"""
import pytest

from runtime.launch_file import LaunchError, parse_launch
from runtime.cli import main as cli_main


@pytest.mark.parametrize("text", ["nodes:\n  - node: scar\x00\n", "nodes:\n  - node: scar # \x1b[A\n"])
def test_a_control_character_is_a_one_line_error(text):
    with pytest.raises(LaunchError) as ei:
        parse_launch(text, "bad.yaml")
    assert "\n" not in str(ei.value), repr(str(ei.value))


def test_cli_says_it_in_one_line(capsys, tmp_path):
    p = tmp_path / "nul.yaml"
    p.write_bytes(b"name: a\x00b\n")
    assert cli_main(["launch", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
