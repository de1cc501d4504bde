"""Review (offline ML CLI): `train --resume` compares only the TrainConfig, not the dataset. A run killed after
epoch 1 on dataset A and resumed with --data B trains its later epochs on B and picks best.pt across validation
losses of two different validation sets, silently (README: resume with other settings is refused)."""
import pytest

pytest.importorskip("torch")

from somv2v.errors import SomError
from tests.synthetic_datasets import write_single_scene
from tests.test_scar_train import train_killed_after_epoch_1


def test_resume_on_another_dataset_is_refused(tmp_path, monkeypatch):
    import somv2v.scar.train as T
    a = write_single_scene(tmp_path / "A", seed=1)
    b = write_single_scene(tmp_path / "B", split=(0, 0, 0, 0, 0, 0, 1, 1), seed=2)
    cfg = T.TrainConfig(vtds=["low"], epochs=2, threads=1, target="count")
    train_killed_after_epoch_1(monkeypatch, cfg, a, tmp_path / "run")
    with pytest.raises(SomError):
        T.train(T.TrainConfig(vtds=["low"], epochs=2, threads=1, target="count"), b, tmp_path / "run",
                resume=True, progress=False)
