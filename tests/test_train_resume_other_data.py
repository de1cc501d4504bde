"""Review (offline ML CLI): `train --resume` compares only the TrainConfig, not the dataset. A run killed after
epoch 1 on dataset A and resumed with --data B trains its later epochs on B and picks best.pt across validation
losses of two different validation sets, silently (README: resume with other settings is refused)."""
import pytest

pytest.importorskip("torch")

from somv2v.errors import SomError
from tests.synthetic_datasets import write_single_scene


def test_resume_on_another_dataset_is_refused(tmp_path, monkeypatch):
    import somv2v.scar.train as T
    a = write_single_scene(tmp_path / "A", seed=1)
    b = write_single_scene(tmp_path / "B", split=(0, 0, 0, 0, 0, 0, 1, 1), seed=2)
    cfg = T.TrainConfig(vtds=["low"], epochs=2, threads=1, target="count")
    real = T._save_atomic

    def kill(obj, path):   # a kill -9 right after epoch 1's checkpoint
        real(obj, path)
        if path.name == "last.pt" and obj["epoch"] == 1:
            raise KeyboardInterrupt

    monkeypatch.setattr(T, "_save_atomic", kill)
    with pytest.raises(KeyboardInterrupt):
        T.train(cfg, a, tmp_path / "run", progress=False)
    monkeypatch.setattr(T, "_save_atomic", real)
    with pytest.raises(SomError):
        T.train(T.TrainConfig(vtds=["low"], epochs=2, threads=1, target="count"), b, tmp_path / "run",
                resume=True, progress=False)
