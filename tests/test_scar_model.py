"""The ScaR SegNet: Table II shapes, learning, ONNX export and torch-free inference."""

import subprocess
import sys

import numpy as np
import pytest

from tests.conftest import HAVE_TORCH

torch_only = pytest.mark.skipif(not HAVE_TORCH, reason="needs PyTorch (the `train` extra)")


def _realistic(n, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.random((n, 3, 80, 80)) * np.array([50.0, 8.0, 100.0])[None, :, None, None]
    x[:, 0] *= rng.random((n, 80, 80)) < 0.1
    return x.astype(np.float32)


def _randomise_bn(model):
    import torch
    g = torch.Generator().manual_seed(0)
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.1, 0.1, generator=g)
            m.running_var.uniform_(0.5, 1.5, generator=g)
            m.bias.data.uniform_(0.05, 0.3, generator=g)
    return model.eval()


@torch_only
def test_paper_configuration_matches_table_ii():
    import torch
    from somv2v.scar.segnet import build, n_params
    m = build("paper").eval()
    assert 29.4e6 < n_params(m) < 29.6e6  # VGG16-width SegNet: 29.5 M
    convs = [c for c in m.modules() if isinstance(c, torch.nn.Conv2d)]
    assert sum(c.kernel_size == (3, 3) for c in convs) == 26  # 13 encoder + 13 decoder
    assert convs[-1].kernel_size == (1, 1) and convs[-1].out_channels == 1
    sizes = []
    hooks = [s.register_forward_hook(lambda mod, i, o: sizes.append(o.shape[-1])) for s in m.encoder]
    with torch.no_grad():
        y = m(torch.rand(2, 3, 80, 80))
    for h in hooks:
        h.remove()
    assert sizes == [80, 40, 20, 10, 5]  # then the fifth pool goes 5 -> 2, unpooled back with output_size
    assert y.shape == (2, 10, 10) and bool((y >= 0).all())


@torch_only
@pytest.mark.parametrize("variant, max_params", [("w4", 1.9e6), ("w8", 0.47e6), ("w8-d10", 0.44e6)])
def test_real_time_variants_share_the_code(variant, max_params):
    import torch
    from somv2v.scar.segnet import build, count_macs, n_params
    m = build(variant)
    assert n_params(m) < max_params
    assert count_macs(m) < count_macs(build("paper")) / 15
    assert m(torch.rand(1, 3, 80, 80)).shape == (1, 10, 10)


@torch_only
def test_a_tiny_model_overfits_a_small_batch():
    import torch
    from somv2v.scar.segnet import build
    torch.manual_seed(0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a tiny model: more threads only fight over the two cores
    m = build("w8-d10")
    x = torch.from_numpy(_realistic(4))
    y = torch.zeros(4, 10, 10)
    y[:, 2:5, 3:6] = torch.rand(4, 3, 3) * 0.5 + 0.1
    opt = torch.optim.Adam(m.parameters(), lr=3e-3)
    losses = []
    for _ in range(120):
        loss = ((m(x) - y) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss))
    torch.set_num_threads(threads)
    assert losses[-1] < 0.1 * losses[0]


@torch_only
def test_onnx_export_matches_pytorch(tmp_path):
    from somv2v.scar.export import export_onnx, parity
    from somv2v.scar.segnet import build
    m = _randomise_bn(build("w8"))
    p = export_onnx(m, tmp_path / "m.onnx", {"config": m.config.to_dict()})
    x = _realistic(5)
    import torch
    with torch.no_grad():
        assert float(m(torch.from_numpy(x)).abs().max()) > 1e-3  # the check is not on zeros
    assert parity(m, p, x) < 1e-4
    assert parity(m, p, x[:1]) < 1e-4  # dynamic batch


@torch_only
def test_a_count_model_returns_densities_per_link_box(tmp_path):
    from somv2v.errors import ModelError
    from somv2v.scar.export import export_onnx
    from somv2v.scar.infer import ScarModel
    from somv2v.scar.segnet import build
    m = _randomise_bn(build("w8-d10"))
    p = export_onnx(m, tmp_path / "c.onnx", {"config": m.config.to_dict(), "target": "count"})
    sm = ScarModel.load(p)
    assert sm.target == "count"
    x = _realistic(3)
    boxes = np.array([[0, 0, 10, 10], [0, 0, 100, 50], [-5, 2, 15, 42]], float)  # cells of 1, 50, 8 m^2
    raw = sm.run(x)
    assert raw.max() > 1e-3
    got = sm.predict(x, boxes)
    assert np.allclose(got, raw / np.array([1.0, 50.0, 8.0])[:, None, None], rtol=1e-6)
    assert np.allclose(sm.predict_batched(x, boxes, batch=2), got)
    with pytest.raises(ModelError, match="pass the link boxes"):
        sm.predict(x)
    with pytest.raises(ModelError, match="2 boxes for 3"):
        sm.predict(x, boxes[:2])


def test_inference_runs_without_torch(tmp_path):
    from somv2v.scar.infer import DEFAULT_MODEL
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "import numpy as np\n"
        "from somv2v.scar.infer import ScarModel\n"
        "m = ScarModel.load()\n"
        "y = m.predict(np.zeros((18, m.channels, 80, 80), np.float32), np.tile([0.0, 0.0, 60.0, 40.0], (18, 1)))\n"
        "assert y.shape == (18, 10, 10), y.shape\n"
        "assert 'torch' not in [k for k, v in sys.modules.items() if v is not None]\n"
        "print('ok', m.metadata['config']['name'])\n")
    if not DEFAULT_MODEL.exists():
        pytest.skip("no shipped model yet")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("ok")


def _onnx_with_input(path, shape):
    """A stand-in model of this input shape whose output is the density grid [batch, 10, 10] (the loader checks
    both): the first channel's top-left 10 x 10 cells."""
    import onnx
    from onnx import TensorProto, helper
    x = helper.make_tensor_value_info("features", TensorProto.FLOAT, shape)
    y = helper.make_tensor_value_info("density", TensorProto.FLOAT, [shape[0], 10, 10])
    ints = lambda name, v: helper.make_tensor(name, TensorProto.INT64, [len(v)], v)  # noqa: E731
    nodes = [helper.make_node("Slice", ["features", "starts", "ends", "axes"], ["cut"]),
             helper.make_node("Squeeze", ["cut", "one"], ["density"])]
    g = helper.make_graph(nodes, "g", [x], [y], initializer=[ints("starts", [0, 0, 0]), ints("ends", [1, 10, 10]),
                                                            ints("axes", [1, 2, 3]), ints("one", [1])])
    onnx.save(helper.make_model(g, opset_imports=[helper.make_opsetid("", 18)]), str(path))
    return path


def test_a_model_with_the_wrong_input_shape_is_refused(tmp_path):
    pytest.importorskip("onnx")
    from somv2v.errors import ModelError
    from somv2v.scar.infer import ScarModel
    p = _onnx_with_input(tmp_path / "wrong.onnx", ["batch", 3, 64, 64])
    with pytest.raises(ModelError, match=r"input shape .*64, 64.* does not match .*3, 80, 80"):
        ScarModel.load(p)
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "evaluate", "--model", str(p), "--data", str(tmp_path)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "does not match" in r.stderr and "Traceback" not in r.stderr


def test_a_model_trained_on_another_version_of_a_layer_is_refused(tmp_path, monkeypatch):
    """The layer versions in a model's metadata must be this code's (features.LAYER_VERSIONS): a model
    without them is version 1 of every layer, so an old sbr_image model stops with one line naming the
    layer, at load and from the CLI; the versions export writes load."""
    onnx = pytest.importorskip("onnx")
    import json

    from somv2v.errors import ModelError
    from somv2v.scar import features
    from somv2v.scar.infer import ScarModel
    assert features.LAYER_VERSIONS["sbr_image"] >= 2

    def model(name, versions):
        p = _onnx_with_input(tmp_path / name, ["batch", 5, 80, 80])
        m = onnx.load(str(p))
        meta = {"feature_layers": ["antennas", "sbr_image"]}
        if versions is not None:
            meta["layer_versions"] = versions
        for k, v in meta.items():
            q = m.metadata_props.add()
            q.key, q.value = k, json.dumps(v)
        onnx.save(m, str(p))
        return p

    old = model("old.onnx", None)
    with pytest.raises(ModelError, match=r"version 1 of the 'sbr_image' layer, this code computes version 2"):
        ScarModel.load(old)
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "evaluate", "--model", str(old), "--data", str(tmp_path)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "'sbr_image' layer" in r.stderr and "Traceback" not in r.stderr
    current = model("current.onnx", features.layer_versions(["antennas", "sbr_image"]))
    assert ScarModel.load(current).layers == ("antennas", "sbr_image")
    monkeypatch.setitem(features.LAYER_VERSIONS, "sbr_image", 3)   # the layer changes again: refused again
    with pytest.raises(ModelError, match="version 2 of the 'sbr_image' layer, this code computes version 3"):
        ScarModel.load(current)


def test_missing_or_broken_model_is_a_clear_error(tmp_path):
    from somv2v.errors import ModelError
    from somv2v.scar.infer import ScarModel
    with pytest.raises(ModelError, match="no such model file"):
        ScarModel.load(tmp_path / "nope.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(ModelError, match="not a loadable ONNX model"):
        ScarModel.load(bad)


def _exported_and_rebuilt(m, path):
    """Export ``m`` (its config in the metadata) and rebuild it from that config: ONNX Runtime and the
    rebuilt model must compute what ``m`` does on a realistic input with one extra layer. Returns
    (the input, m's train_output on it)."""
    import torch

    from somv2v.scar.export import export_onnx, parity
    from somv2v.scar.segnet import build
    x = np.concatenate([_realistic(3), np.random.default_rng(1).random((3, 1, 80, 80), np.float32)], axis=1)
    out = export_onnx(m, path, {"config": m.config.to_dict()})
    assert parity(m, out, x) < 1e-4
    from somv2v.scar.features import layer_versions
    from somv2v.scar.infer import ScarModel
    assert ScarModel.load(out).metadata["layer_versions"] == layer_versions(m.config.layers)  # the versions it was trained on
    again = build(m.config.to_dict())
    again.load_state_dict(m.state_dict())
    with torch.no_grad():
        a, b = m.eval().train_output(torch.from_numpy(x)), again.eval().train_output(torch.from_numpy(x))
    assert torch.equal(a, b)
    return x, a


@torch_only
def test_the_skip_variant_exports_and_rebuilds_from_its_metadata(tmp_path):
    """-skip: the encoder's 10 x 10 features join the head; the exported model and a model rebuilt
    from the metadata's config compute what the trained one does."""
    import torch

    from somv2v.scar.segnet import build, variant_config

    torch.manual_seed(0)
    m = _randomise_bn(build(variant_config("w8-d10-skip", layers=("specular",), head="occ-count")))
    assert m.config.skip and m.config.decoder_stages == 2 and m.config.in_channels == 4
    assert m.skip_conv[0].in_channels == 32 + 32  # decoder output + encoder after the third pool (w8)
    x, a = _exported_and_rebuilt(m, tmp_path / "skip.onnx")
    # the skip path is live: without the encoder's features the output changes
    with torch.no_grad():
        m.skip_conv[0].weight[:, 32:] = 0.0
        assert not torch.allclose(m.train_output(torch.from_numpy(x)), a)


@torch_only
def test_the_input_skip_variant_exports_and_its_pooled_inputs_reach_the_head(tmp_path):
    """-skip-in: the scaled input maps, mean- and max-pooled to the label grid, join the head beside the
    encoder's features; exported, rebuilt from the metadata, and live (zeroing their weights changes the
    output)."""
    import torch

    from somv2v.scar.segnet import build, variant_config

    torch.manual_seed(0)
    m = _randomise_bn(build(variant_config("w8-d10-skip-in", layers=("specular",))))
    assert m.config.skip and m.config.input_skip and m.config.in_channels == 4
    assert m.skip_conv[0].in_channels == 32 + 32 + 2 * 4
    x, a = _exported_and_rebuilt(m, tmp_path / "skip_in.onnx")
    with torch.no_grad():
        m.skip_conv[0].weight[:, 64:] = 0.0
        assert not torch.allclose(m.train_output(torch.from_numpy(x)), a)
