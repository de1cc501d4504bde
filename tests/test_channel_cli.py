"""`somv2v channel fit` / `validate` end to end on a small synthetic ray-traced dataset, and their errors."""
import json
from pathlib import Path

import numpy as np
import pytest

from somv2v import C, FC

# the previous default ScaR model (paper layers only): the synthetic shards below have no LiDAR that
# the shipped model's point layers (specular...) could be computed from
FAST = Path(__file__).resolve().parent.parent / "somv2v" / "data" / "scar_fast.onnx"

LAM = C / FC


def _write_dataset(root, vtd="high", n=36, seed=0):
    """Two links in a street canyon: walls at y = +-8 m (LiDAR sees them), a few wall scatterers,
    LoS + ground + single-bounce + one two-bounce path per link, exact geometry and Doppler."""
    rng = np.random.default_rng(seed)
    d = root / vtd
    d.mkdir(parents=True)
    split = [0] * 18 + [2] * (n - 18)
    (d / "manifest.json").write_text(json.dumps({"format_version": 1, "vtd": vtd, "snapshots": n, "rate_hz": 10.0,
                                                 "links": ["A-B", "B-A"], "objects": ["ground", "wall"],
                                                 "split": split}))
    walls = np.array([[x, s * 8.0, 1.7] for x in (-20.0, -8.0, 3.0, 12.0, 24.0) for s in (-1, 1)])
    for k in range(1, n + 1):
        t = (k - 1) / 10.0
        A = np.array([-30.0 + 1.0 * t, -2.0, 1.7]); vA = np.array([1.0, 0, 0])
        B = np.array([30.0 - 0.8 * t, 2.0, 1.7]); vB = np.array([-0.8, 0, 0])
        feats, labels, boxes, tp, rp, tv, rv = [], [], [], [], [], [], []
        off, delay, gain, dop, pk, pv, po, pc = [0], [], [], [], [], [], [], []
        soff, scat = [0], []
        for tx, rx, vt, vr in ((A, B, vA, vB), (B, A, vB, vA)):
            box = np.array([-40.0, -10.0, 40.0, 10.0])
            f = np.zeros((3, 80, 80), np.float32)
            for yw in (-8.0, 8.0):
                j = int((yw - box[1]) / 20.0 * 80)
                j = min(j, 79)
                f[0, :, j] = 5.0
                f[1, :, j] = 6.0
            lab = np.zeros((10, 10), np.float32)
            for s in walls:
                i = int((s[0] - box[0]) / 8.0); j = int((s[1] - box[1]) / 2.0)
                lab[min(i, 9), min(j, 9)] += 1 / 16.0
            paths = []
            Dv = rx - tx
            paths.append((np.linalg.norm(Dv), 1.0 / np.linalg.norm(Dv), np.dot(Dv, vt - vr) / (LAM * np.linalg.norm(Dv)), [0, 0], [[0, 0, 0], [0, 0, 0]], 0))
            img = rx * np.array([1, 1, -1])
            L = np.linalg.norm(img - tx)
            g = tx + (img - tx) * tx[2] / (tx[2] + rx[2])
            fg = (np.dot(g - tx, vt) / np.linalg.norm(g - tx) + np.dot(g - rx, vr) / np.linalg.norm(g - rx)) / LAM
            paths.append((L, 0.5 / L, fg, [1, 0], [g, [0, 0, 0]], 1))
            for s in walls:
                L = np.linalg.norm(s - tx) + np.linalg.norm(rx - s)
                fs = (np.dot(s - tx, vt) / np.linalg.norm(s - tx) + np.dot(s - rx, vr) / np.linalg.norm(s - rx)) / LAM
                paths.append((L, 0.2 * 10 ** (-rng.normal(0, 2) / 20) / L, fs, [1, 0], [s, [0, 0, 0]], 2))
            s1, s2 = walls[2], walls[7]
            L = np.linalg.norm(s1 - tx) + np.linalg.norm(s2 - s1) + np.linalg.norm(rx - s2)
            fs = (np.dot(s1 - tx, vt) / np.linalg.norm(s1 - tx) + np.dot(s2 - rx, vr) / np.linalg.norm(s2 - rx)) / LAM
            paths.append((L, 0.05 / L, fs, [1, 1], [s1, s2], 2))
            for L, a, fd, kk, vv, cl in paths:
                tau = L / C
                delay.append(tau); gain.append(a * LAM / (4 * np.pi) * np.exp(-2j * np.pi * FC * tau)); dop.append(fd)
                pk.append(kk); pv.append(vv); po.append([1 if x else -1 for x in kk]); pc.append(cl)
            off.append(len(delay))
            scat += [list(s) for s in walls]
            soff.append(len(scat))
            feats.append(f.astype(np.float16)); labels.append(lab); boxes.append(box)
            tp.append(tx); rp.append(rx); tv.append(vt); rv.append(vr)
        p = np.abs(np.array(gain)) ** 2
        lp = []
        for li in range(2):
            sl = slice(off[li], off[li + 1])
            lp.append(np.bincount(np.array(pc)[sl], weights=p[sl], minlength=4)[:4])
        np.savez(d / f"snap_{k:05d}.npz", features=np.stack(feats), labels=np.stack(labels),
                 boxes=np.stack(boxes).astype(np.float32), tx_pos=np.stack(tp).astype(np.float32),
                 rx_pos=np.stack(rp).astype(np.float32), tx_vel=np.stack(tv).astype(np.float32),
                 rx_vel=np.stack(rv).astype(np.float32), link_power=np.stack(lp),
                 path_offsets=np.array(off, np.int64), path_delay=np.array(delay),
                 path_gain=np.array(gain, np.complex64), path_doppler=np.array(dop, np.float32),
                 path_kind=np.array(pk, np.uint8), path_vertices=np.array(pv, np.float32),
                 path_object=np.array(po, np.int32), path_class=np.array(pc, np.uint8),
                 scat_offsets=np.array(soff, np.int64), scatterers=np.array(scat, np.float32),
                 snapshot=np.int32(k), gain_convention=np.str_("baseband"))


@pytest.fixture()
def dataset(tmp_path):
    root = tmp_path / "data"
    _write_dataset(root)
    return root


def test_fit_then_validate(dataset, tmp_path, capsys):
    from runtime.cli import main
    params = tmp_path / "channel_params.json"
    assert main(["channel", "fit", "--data", str(dataset), "--out", str(params), "--vartheta-snapshots", "0"]) == 0
    doc = json.loads(params.read_text())
    p = doc["vtd"]["high"]
    assert p["fitted"] is True
    assert abs(p["theta_gr"] + p["theta_s"] + p["theta_d"] - 1) < 1e-9
    assert p["chi_s"] >= 0 and p["sigma_rho_s_db"] > 0
    # the two-bounce path: virtual delay = |s2 - s1| / c
    assert 1e-9 < p["tau_virtual_mean_s"] < 1e-7
    assert (tmp_path / "channel_params_fit_high.png").exists()
    # LoS present in every training snapshot: K from P_LoS / P_rest
    assert p["k_factor_db"] > 0
    out = tmp_path / "val"
    rc = main(["channel", "validate", "--data", str(dataset), "--params", str(params), "--out", str(out),
               "--windows", "1", "--no-3gpp", "--density", str(FAST)])
    text = capsys.readouterr().out
    assert rc == 0
    for word in ("proposed", "random scatterer positions", "no time consistency", "RMSE"):
        assert word in text
    for fig in ("fig11_fcf_bands.png", "fig12_tacf_vtd.png", "fig13_dpsd_vs_rt.png", "fig14_tacf_baselines.png"):
        assert (out / fig).stat().st_size > 1000
    table = json.loads((out / "error_table.json").read_text())
    for view in ("sub", "one"):
        doc = table["sets"]["high"]["views"][view]
        e = doc["proposed"]["rmse"]
        assert e is not None and 0 <= e < 1
        for key in ("rmse", "w1", "tacf20", "dspread", "npaths"):
            assert key in doc["proposed"] and key + "_se" in doc["proposed"] and key in doc["rt"]
        assert "d_rmse" in doc["no_consistency"] and "lowest_rmse" in doc["goals"]


def test_validate_without_data_is_a_clean_error(tmp_path, capsys):
    from runtime.cli import main
    rc = main(["channel", "validate", "--data", str(tmp_path / "nothing"), "--no-3gpp"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "no ray-traced dataset" in err and "Traceback" not in err


def test_validate_never_uses_training_snapshots(tmp_path, capsys):
    from runtime.cli import main
    root = tmp_path / "data"
    _write_dataset(root, n=12)          # 12 snapshots, all in train
    m = json.loads((root / "high" / "manifest.json").read_text())
    m["split"] = [0] * 12
    (root / "high" / "manifest.json").write_text(json.dumps(m))
    rc = main(["channel", "validate", "--data", str(root), "--no-3gpp", "--out", str(tmp_path / "v")])
    assert rc == 2
    assert "test" in capsys.readouterr().err


def test_validate_with_a_missing_scar_model_is_a_clean_error(dataset, tmp_path, capsys):
    from runtime.cli import main
    rc = main(["channel", "validate", "--data", str(dataset), "--no-3gpp", "--density", str(tmp_path / "none.onnx"),
               "--out", str(tmp_path / "v")])
    err = capsys.readouterr().err
    assert rc == 2 and "no such model file" in err and "Traceback" not in err


def test_validate_feeds_scar_predictions_or_labels(dataset):
    import numpy as np
    from somv2v.channel.rtdata import RTDataset
    from somv2v.scar.infer import ScarModel
    s = RTDataset(dataset, "high").snapshots_in("test")[0]
    lab = RTDataset(dataset, "high").link(s, 0)
    model = ScarModel.load(FAST)  # the synthetic shards have no LiDAR to regenerate for point layers
    pred = RTDataset(dataset, "high", scar=model).link(s, 0)
    want = model.predict(lab.features[None], lab.box[None])[0]
    assert np.allclose(pred.density, want, atol=1e-6)
    assert np.array_equal(lab.box, pred.box)


def test_validate_runs_on_a_held_out_scene(tmp_path, capsys):
    """A held-out world (`dataset build --role test`: every snapshot test) validates with no train
    split of its own: its windows start at its first snapshot."""
    from runtime.cli import main
    from somv2v.world.dataset import BuildConfig, role_split
    root = tmp_path / "data"
    _write_dataset(root, n=9)
    m = json.loads((root / "high" / "manifest.json").read_text())
    m["split"] = role_split(9, BuildConfig(), "test").tolist()
    m["role"] = "test"
    (root / "high" / "manifest.json").write_text(json.dumps(m))
    out = tmp_path / "v"
    assert main(["channel", "validate", "--data", str(root), "--no-3gpp", "--no-fcf", "--windows", "4",
                 "--out", str(out), "--density", str(FAST)]) == 0
    assert "1 test windows" in capsys.readouterr().out
    assert json.loads((out / "error_table.json").read_text())["sets"]["high"]["n_window_links"] == 2


def test_validate_with_a_point_layer_model_on_shards_without_lidar_is_one_line(dataset, tmp_path, capsys):
    """The shipped model needs the LiDAR points (specular layers); shards whose manifest cannot
    regenerate them stop the command with one line that names the way out."""
    from runtime.cli import main
    from somv2v.scar.infer import ScarModel
    if not any(x in ("specular", "specular2", "mirror") for x in ScarModel.load().layers):
        pytest.skip("the shipped model has no point layers")
    rc = main(["channel", "validate", "--data", str(dataset), "--no-3gpp", "--windows", "1", "--out", str(tmp_path / "v")])
    err = capsys.readouterr().err
    assert rc == 2 and "need the LiDAR points" in err and "scar_fast.onnx" in err and "Traceback" not in err
