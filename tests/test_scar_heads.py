"""Heads and losses for a sparse target (issue 10, item 3), and the training options' guards."""

import numpy as np
import pytest

from tests.conftest import HAVE_TORCH

pytestmark = pytest.mark.skipif(not HAVE_TORCH, reason="needs PyTorch (the `train` extra)")


def _model(head, layers=()):
    import torch

    from somv2v.scar.segnet import build, variant_config
    torch.manual_seed(0)
    return build(variant_config("w8-d10", layers, head))


@pytest.mark.parametrize("head", ["relu", "softplus", "linear", "occ-count"])
def test_a_dead_output_still_gets_a_gradient_except_with_the_relu_head(head):
    """Review finding 4: where the paper's final ReLU outputs exactly 0 on a label-positive cell,
    no gradient reaches it. The other heads keep one."""
    import torch

    from somv2v.scar.train import TrainConfig, make_loss
    m = _model(head)
    with torch.no_grad():  # every pre-activation far below 0 (after the BN, which would undo a conv bias)
        if head == "occ-count":
            m.head_conv.bias.copy_(torch.tensor([-50.0, 0.0]))
        else:
            m.head_bn.bias.fill_(-50.0)
    m.train()
    x = torch.rand(4, 3, 80, 80) * torch.tensor([5.0, 8.0, 100.0]).view(1, 3, 1, 1)
    y = torch.zeros(4, 10, 10)
    y[:, 3, 4] = 2.0  # label-positive cells (2 scatterers)
    cfg = TrainConfig(target="count", head=head, loss="mse")
    out = m.train_output(x)
    if head == "relu":
        assert float(out.detach().abs().max()) == 0.0
    make_loss(cfg)(out, y).backward()
    g = float(m.head_conv.weight.grad.abs().sum())
    assert (g == 0.0) if head == "relu" else (g > 0.0)


def test_inference_output_is_never_negative_and_occ_count_zeroes_unlikely_cells():
    import torch
    x = torch.rand(2, 3, 80, 80)
    for head in ("linear", "occ-count"):
        m = _model(head).eval()
        with torch.no_grad():
            (m.head_conv if head == "occ-count" else m.head_bn).bias.fill_(-50.0)
            y = m(x)
        assert float(y.min()) == 0.0 and float(y.max()) == 0.0  # clamped / below the occupancy threshold
    m = _model("occ-count").eval()
    with torch.no_grad():
        m.head_conv.bias.copy_(torch.tensor([50.0, 0.0]))
        y = m(x)
    assert float(y.min()) >= 1.0  # occupied cells hold at least one scatterer


def test_occ_count_loss_rewards_the_right_occupancy_and_count():
    import torch

    from somv2v.scar.train import TrainConfig, make_loss
    y = torch.zeros(1, 10, 10)
    y[0, 2, 2] = 3.0
    for occ_loss in ("focal", "bce"):
        for count_loss in ("poisson", "l1"):
            f = make_loss(TrainConfig(target="count", head="occ-count", occ_loss=occ_loss, count_loss=count_loss))
            good = torch.stack([torch.where(y > 0, 8.0, -8.0), torch.where(y > 0, 3.0, 1.0)], 1)
            bad = torch.stack([torch.where(y > 0, -8.0, 8.0), torch.where(y > 0, 1.0, 1.0)], 1)
            assert float(f(good, y)) < float(f(bad, y))


def test_density_count_weight_is_p_regs_weighting():
    """--count-weight density: the count loss is the density error P_reg sums (a sample's cells weigh
    1 / their area), so a miscount on a short link's small cells costs more than on a long link's."""
    import numpy as np
    import torch

    from somv2v.scar.features import label_cell_area
    from somv2v.scar.train import DENSITY_WEIGHT_MAX, TrainConfig, make_loss, sample_weights
    cfg = TrainConfig(target="count", head="occ-count", occ_loss="bce", count_loss="l1", count_weight="density")
    cfg.check()
    boxes = np.array([[0, 0, 1, 1], [0, 0, 10, 10], [0, 0, 30, 30], [0, 0, 100, 100]], np.float64)
    split = {"boxes": boxes, "labels": np.zeros((4, 10, 10), np.float32)}  # cells of 0.01, 1, 9 and 100 m^2
    w = sample_weights(cfg, split)
    area = label_cell_area(boxes, 10)
    np.testing.assert_allclose(w[1:] * area[1:], w[1] * area[1], rtol=1e-6)  # weight x area is one constant
    assert w[0] == DENSITY_WEIGHT_MAX  # but a tiny box's 500 medians are capped
    assert sample_weights(TrainConfig(target="count", head="occ-count"), split) is None
    w = w[[1, 3]]  # the 1 and the 100 m^2 cells
    f = make_loss(cfg)
    y = torch.zeros(2, 10, 10)
    y[:, 3, 3] = 2.0
    occ = torch.where(y > 0, 8.0, -8.0)
    wrong_short = torch.stack([occ, torch.where(y > 0, torch.tensor([[[3.0]], [[2.0]]]), 1.0)], 1)
    wrong_long = torch.stack([occ, torch.where(y > 0, torch.tensor([[[2.0]], [[3.0]]]), 1.0)], 1)
    wt = torch.from_numpy(w)
    assert float(f(wrong_short, y, None, wt)) > 10 * float(f(wrong_long, y, None, wt)) - 1e-3
    assert abs(float(f(wrong_short, y)) - float(f(wrong_long, y))) < 1e-6  # unweighted: they cost the same
    # --occ-weight density: missing the short link's positive cell costs more than the long link's
    g = make_loss(TrainConfig(target="count", head="occ-count", occ_loss="bce", count_loss="l1", occ_weight="density"))
    cnt = torch.where(y > 0, 2.0, 1.0)
    miss = torch.where(y > 0, -4.0, -8.0)
    miss_short = torch.stack([torch.stack([miss[0], occ[1]]), cnt], 1)
    miss_long = torch.stack([torch.stack([occ[0], miss[1]]), cnt], 1)
    assert float(g(miss_short, y, None, wt)) > 10 * float(g(miss_long, y, None, wt))
    assert abs(float(f(miss_short, y)) - float(f(miss_long, y))) < 1e-6


def test_settings_that_cannot_train_are_refused_by_name():
    from somv2v.errors import ModelError, SomError
    from somv2v.scar.train import TrainConfig
    for kw, msg in ((dict(head="occ-count"), "use --target count"), (dict(head="linear", loss="poisson"), "Poisson"),
                    (dict(select="test_p_reg"), "unknown select"), (dict(reverse="union"), "unknown reverse"),
                    (dict(layers=["sonar"]), "unknown feature layers"),
                    (dict(target="count", count_weight="density"), "only the occ-count head"),
                    (dict(target="count", head="occ-count", count_weight="density", point_aug={"prob": 0.5}),
                     "box jitter"), (dict(count_weight="area"), "unknown count_weight")):
        with pytest.raises((ModelError, SomError), match=msg):
            TrainConfig(**kw).check()


def test_point_aug_option_parsing():
    from somv2v.errors import SomError
    from somv2v.scar.cli import _point_aug
    assert _point_aug(None) == {}
    d = _point_aug("yaw_deg=90,dropout=0.2")
    assert d["yaw_deg"] == 90 and d["dropout"] == 0.2 and d["prob"] == 0.5
    assert _point_aug("on")["yaw_deg"] == 180
    for bad in ("spin=3", "yaw_deg=lots", "yaw_deg"):
        with pytest.raises(SomError, match="--point-aug"):
            _point_aug(bad)


def test_a_transpose_swaps_the_cell_width_and_height_layers():
    import torch

    from somv2v.scar.train import dihedral_augment, layer_channels
    ch = layer_channels(("antennas", "cell_size"))
    assert ch == {"antennas": [3], "cell_size": [4, 5]}
    x = torch.zeros(64, 6, 80, 80)
    x[:, 4], x[:, 5] = 0.5, 2.0  # cells 0.5 m wide, 2 m high
    x[:, 0, 10, 20] = 1.0
    y = torch.zeros(64, 10, 10)
    y[:, 1, 2] = 1.0
    xa, ya = dihedral_augment(x, y, np.random.default_rng(0), [tuple(ch["cell_size"])])
    swapped = xa[:, 4, 0, 0] == 2.0
    assert 0 < int(swapped.sum()) < 64 and bool(torch.all(xa[swapped, 5] == 0.5))
    # transposed samples are those whose label cell (1, 2) now has its row in {2, 7} (flips give 1 or 8)
    row = ya.reshape(64, -1).argmax(1) // 10
    assert bool(torch.all(((row == 2) | (row == 7)) == swapped))


def test_export_can_set_the_occ_count_threshold(tmp_path):
    """`somv2v export --occ-threshold T`: the occupancy cut is not learnt, so it may be chosen on
    validation data after training; the ONNX model and its metadata carry the new cut."""
    import torch

    from somv2v.errors import SomError
    from somv2v.scar.cli import _export
    from somv2v.scar.infer import ScarModel
    m = _model("occ-count").eval()
    with torch.no_grad():  # occupancy logit = log(0.3/0.7) everywhere: sigmoid 0.3
        m.head_conv.weight[0].zero_()
        m.head_conv.bias.copy_(torch.tensor([float(np.log(0.3 / 0.7)), 0.0]))
    ck = tmp_path / "c.pt"
    torch.save({"model": m.state_dict(), "config": m.config.to_dict(), "train_config": {"target": "count"},
                "epoch": 1, "best_val": 0.0}, ck)
    x = (np.random.default_rng(0).random((2, 3, 80, 80)) * 5).astype(np.float32)
    boxes = np.array([[0.0, 0.0, 50.0, 50.0]] * 2)
    nz = {}
    for t in (None, 0.2):
        out = tmp_path / f"m{t}.onnx"
        assert _export(ck, out, None, "high", t) == 0
        sm = ScarModel.load(out)
        assert sm.metadata["config"]["occ_threshold"] == (0.5 if t is None else 0.2)
        nz[t] = int((sm.predict_batched(x, boxes) > 0).sum())
    assert nz[None] == 0 and nz[0.2] == 2 * 10 * 10  # every cell at p = 0.3: below 0.5, above 0.2
    with pytest.raises(SomError, match="should be in"):
        _export(ck, tmp_path / "bad.onnx", None, "high", 1.5)


def test_an_exported_model_takes_a_new_cut_without_its_checkpoint(tmp_path, capsys):
    """`somv2v export MODEL.onnx --occ-threshold T` rewrites the graph's one cut (no torch, no
    checkpoint): the cells called non-zero follow the new cut, their counts are the model's, and the
    metadata says what was set and why. A model of another head has no cut to set and is refused."""
    import torch

    from runtime.cli import main
    from somv2v.errors import SomError
    from somv2v.scar.export import export_onnx
    from somv2v.scar.infer import ScarModel
    from somv2v.scar.recut import set_occ_threshold
    m = _model("occ-count").eval()
    with torch.no_grad():  # occupancy logit = log(0.3/0.7) everywhere: sigmoid 0.3
        m.head_conv.weight[0].zero_()
        m.head_conv.bias.copy_(torch.tensor([float(np.log(0.3 / 0.7)), 0.0]))
    src = export_onnx(m, tmp_path / "m.onnx", {"config": m.config.to_dict()})
    x = (np.random.default_rng(0).random((2, 3, 80, 80)) * 5).astype(np.float32)
    with torch.no_grad():
        count = m.train_output(torch.from_numpy(x))[:, 1].numpy()
    got = {}
    for cut in (0.2, 0.4):
        out = tmp_path / f"cut{cut}.onnx"
        assert main(["export", str(src), "--out", str(out), "--occ-threshold", f"{cut}", "--why", "val 1 % FA"]) == 0
        sm = ScarModel.load(out)
        assert sm.metadata["config"]["occ_threshold"] == pytest.approx(cut)
        assert sm.metadata["occ_threshold_set"] == {"from": 0.5, "to": cut, "why": "val 1 % FA"}
        got[cut] = sm.run(x)
    assert not (ScarModel.load(src).run(x) > 0).any()          # the trained cut, 0.5: p = 0.3 is below it
    np.testing.assert_allclose(got[0.2], count, rtol=1e-5)       # 0.2: every cell, with the model's counts
    assert not (got[0.4] > 0).any()
    assert main(["export", str(tmp_path / "cut0.2.onnx"), "--out", str(tmp_path / "back.onnx"),
                 "--occ-threshold", "0.5"]) == 0                  # and back: the same as exported
    np.testing.assert_array_equal(ScarModel.load(tmp_path / "back.onnx").run(x), ScarModel.load(src).run(x))
    relu = _model("relu").eval()
    plain = export_onnx(relu, tmp_path / "relu.onnx", {"config": relu.config.to_dict()})
    with pytest.raises(SomError, match="not occ-count"):
        set_occ_threshold(plain, tmp_path / "x.onnx", 0.3)
    with pytest.raises(SomError, match="should be in"):
        set_occ_threshold(src, tmp_path / "x.onnx", 1.5)
    capsys.readouterr()
    assert main(["export", str(src), "--out", str(tmp_path / "x.onnx")]) != 0   # one line, no traceback
    err = capsys.readouterr().err
    assert "only be re-exported with --occ-threshold" in err and "Traceback" not in err


def test_distillation_mixes_the_teachers_occupancy_into_the_bce_target():
    """--teacher/--distill: at a label-zero cell the teachers call certain, the target is the weight
    (0.5 here), so the loss is lowest at an occupancy of one half, not at zero."""
    import torch

    from somv2v.scar.train import TrainConfig, make_loss
    cfg = TrainConfig(target="count", head="occ-count", occ_loss="bce", teachers=["t.pt"], distill=0.5)
    cfg.check()
    f = make_loss(cfg)
    y = torch.zeros(1, 10, 10)
    soft = torch.zeros(1, 10, 10)
    soft[0, 4, 4] = 1.0

    def loss_at(logit):
        out = torch.stack([torch.full((1, 10, 10), -8.0), torch.ones(1, 10, 10)], 1)
        out[0, 0, 4, 4] = logit
        return float(f(out, y, soft))
    assert loss_at(0.0) < loss_at(-8.0) and loss_at(0.0) < loss_at(8.0)
    out = torch.stack([torch.full((1, 10, 10), -8.0), torch.ones(1, 10, 10)], 1)
    assert float(f(out, y)) < float(f(out, y, soft))  # without soft: the label alone, as before


def test_distillation_settings_that_cannot_work_are_refused():
    from somv2v.errors import ModelError
    from somv2v.scar.train import TrainConfig
    base = dict(target="count", head="occ-count", occ_loss="bce")
    for kw, msg in ((dict(teachers=["t.pt"], distill=0.0), "needs both"), (dict(distill=0.5), "needs both"),
                    (dict(teachers=["t.pt"], distill=1.0), "should be in"),
                    (dict(teachers=["t.pt"], distill=0.5, occ_loss="focal"), "occ-loss bce"),
                    (dict(teachers=["t.pt"], distill=0.5, point_aug={"prob": 0.5}), "point-aug")):
        with pytest.raises(ModelError, match=msg):
            TrainConfig(**{**base, **kw}).check()
