"""Does INT8 pay for ScaR? Static QDQ quantisation of an ONNX model, its accuracy and its speed.

Calibrates on validation-split features (never the test split), writes the INT8 model, then
reports P_cla / P_reg on the test split for both models and the 18-link inference time, FP32 and
INT8 interleaved in one run (median of ``--repeats``).

    .venv/bin/python benchmarks/quantize_scar.py --data data --out /tmp/scar_int8.onnx
"""

import argparse
import os
import time
from pathlib import Path

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=None, help="FP32 ONNX model (default: the shipped one)")
    ap.add_argument("--data", default="data")
    ap.add_argument("--out", default="scar_int8.onnx")
    ap.add_argument("--calib", type=int, default=512, help="validation samples for calibration")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=30)
    args = ap.parse_args()
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static

    from somv2v.scar.evaluate import evaluate
    from somv2v.scar.infer import DEFAULT_MODEL, ScarModel
    from somv2v.world.dataset import load_samples

    src = Path(args.model) if args.model else DEFAULT_MODEL
    fp32 = ScarModel.load(src, threads=args.threads)
    rng = np.random.default_rng(0)
    va = np.concatenate([load_samples(Path(args.data), v, "val")["features"] for v in ("high", "medium", "low")])
    x = va[rng.choice(len(va), min(args.calib, len(va)), replace=False)].astype(np.float32)

    class Calib(CalibrationDataReader):
        def __init__(self):
            self.it = iter([{fp32.input_name: x[i:i + 16]} for i in range(0, len(x), 16)])

        def get_next(self):
            return next(self.it, None)

    reader = Calib()
    quantize_static(str(src), args.out, reader, quant_format=QuantFormat.QDQ, per_channel=True,
                    activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8)
    import onnx  # keep the metadata (target, config) of the FP32 model
    m_src, m_q = onnx.load(str(src)), onnx.load(args.out)
    del m_q.metadata_props[:]
    m_q.metadata_props.extend(m_src.metadata_props)
    onnx.save(m_q, args.out)
    int8 = ScarModel.load(args.out, threads=args.threads)
    print(f"INT8 model: {args.out} ({Path(args.out).stat().st_size / 2**20:.2f} MiB, "
          f"FP32 {src.stat().st_size / 2**20:.2f} MiB)")
    for name, path in (("FP32", src), ("INT8", args.out)):
        res = evaluate(path, Path(args.data), ["high", "medium", "low"], "test", threads=args.threads)
        print(f"{name}: " + "  ".join(f"{v} P_cla {100 * r['model']['p_cla']:.1f} % P_reg {100 * r['model']['p_reg']:.1f} %"
                                      for v, r in res["vtd"].items()))
    x18 = va[:18].astype(np.float32)
    b18 = np.tile([0.0, 0.0, 50.0, 50.0], (18, 1))
    t = {"FP32": [], "INT8": []}
    for m in (fp32, int8):
        for _ in range(3):
            m.predict(x18, b18)
    for _ in range(args.repeats):
        for name, m in (("FP32", fp32), ("INT8", int8)):
            t0 = time.perf_counter()
            m.predict(x18, b18)
            t[name].append(time.perf_counter() - t0)
    f, q = np.median(t["FP32"]) * 1e3, np.median(t["INT8"]) * 1e3
    print(f"18 links, {args.threads} threads, median of {args.repeats} (load {os.getloadavg()[0]:.1f}): "
          f"FP32 {f:.1f} ms, INT8 {q:.1f} ms, INT8/FP32 {q / f:.2f}")


if __name__ == "__main__":
    main()
