"""Review (offline ML CLI): the held-out scenes are told apart from the training scenes by file stem only. The same
world under another file name (a copy of a training scene given as --test-scenarios) is accepted, although
scene_list computes every scene's scenario_sha256: the "never trained or selected on" test scene is a training
scene (somv2v/world/dataset.py scene_list)."""
import shutil

import pytest

from somv2v.errors import SomError
from somv2v.world.scenario import DEFAULT_SCENARIO


def test_a_held_out_scene_identical_to_a_training_scene_is_refused(tmp_path):
    from somv2v.world.dataset import scene_list
    train = tmp_path / "train_world.yaml"
    test = tmp_path / "test_world.yaml"
    shutil.copy(DEFAULT_SCENARIO, train)
    shutil.copy(DEFAULT_SCENARIO, test)
    with pytest.raises(SomError, match="--scenario FILE --role test"):   # and how to evaluate on such a variant
        scene_list({"train": [train], "val": [], "test": [test]})
