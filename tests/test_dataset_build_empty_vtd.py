"""Review (offline ML CLI): `dataset build --vtd ,` (or --vtd "") is taken: rc 0, "0 samples ... x 0 VTD", and a
multi-scene build writes scenes.json with "vtds": [], after which every real build into that --out is refused
("was built with other scenes, roles, VTDs or --every (VTDs [], ...)"). train/evaluate refuse the same value
("--vtd: give at least one traffic density")."""
from runtime.cli import main as cli_main
from somv2v.world.scenario import DEFAULT_SCENARIO
from tests.test_bad_input_cli import one_line_error


def test_an_empty_vtd_list_is_refused_and_writes_nothing(capsys, tmp_path):
    out = tmp_path / "ds"
    one_line_error(capsys, ["dataset", "build", "--scenarios", str(DEFAULT_SCENARIO), "--vtd", ",", "--every", "1500",
                            "--out", str(out), "--quiet"], "--vtd")
    assert not (out / "scenes.json").exists()


def test_an_empty_vtd_list_is_refused_for_a_single_scene_build(capsys, tmp_path):
    one_line_error(capsys, ["dataset", "build", "--scenario", str(DEFAULT_SCENARIO), "--vtd", "", "--snapshots", "1",
                            "--out", str(tmp_path / "ds"), "--quiet"], "--vtd")
