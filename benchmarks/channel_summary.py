"""Markdown tables from one or more `somv2v channel validate` error tables (issue 11).

    python benchmarks/channel_summary.py "Table I=docs/figures/channel/error_table.json" \
        "urban=docs/figures/channel/error_table_urban.json" [--view sub|one] [--goals-only]

Prints, per data set (label, VTD): every model's TACF RMSE, DPSD W1 (mean +- bootstrap SE by
unordered link), the paired differences to the proposed model, |TACF| at 20 ms, RMS Doppler spread
and paths per frame next to the ray tracer; then the goals of issue 11 ("What it must show") with
the margin by which each is met or missed.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

LABELS = {"rt": "**ray tracing**", "proposed": "proposed", "proposed_lidar": "proposed, LiDAR placement",
          "3gpp_38901": "TR 38.901 UMi", "3gpp_37885": "TR 37.885 V2V", "random_positions": "random positions",
          "no_consistency": "no time consistency"}
BASELINES = ("3gpp_38901", "3gpp_37885", "random_positions", "no_consistency")


def _pm(m, se, f="{:.3f}"):
    return f"{f.format(m)} ± {f.replace('+', '').format(se)}"


def _sets(specs):
    for spec in specs:
        label, _, path = spec.partition("=")
        doc = json.loads(Path(path).read_text())
        for vtd, s in doc["sets"].items():
            yield f"{vtd}, {label}", s


def model_table(specs, view="sub") -> str:
    rows = ["| data | model | RMSE \\|TACF\\| 0–50 ms | W1 DPSD (Hz) | Δ RMSE vs proposed | Δ W1 vs proposed "
            "| \\|TACF\\| @ 20 ms | RMS Doppler spread (Hz) | paths / frame |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, s in _sets(specs):
        v = s["views"][view]
        for m in ["rt"] + [k for k in LABELS if k in v and k != "rt"]:
            d = v[m]
            if m == "rt":
                rows.append(f"| {name} ({s['n_window_links']} window-links) | {LABELS[m]} | – | – | – | – | "
                            f"{d['tacf20']:.3f} | {d['dspread']:.0f} | {d['npaths']:.0f} |")
                continue
            dr = _pm(d["d_rmse"], d["d_rmse_se"], "{:+.3f}") if "d_rmse" in d else "–"
            dw = _pm(d["d_w1"], d["d_w1_se"], "{:+.1f}") if "d_w1" in d else "–"
            rows.append(f"| {name} | {LABELS[m]} | {_pm(d['rmse'], d['rmse_se'])} | {_pm(d['w1'], d['w1_se'], '{:.1f}')} "
                        f"| {dr} | {dw} | {d['tacf20']:.3f} | {d['dspread']:.0f} | {d['npaths']:.1f} |")
    return "\n".join(rows)


def _closest(v, key):
    """The baseline with the smallest paired difference (the proposed model's closest competitor)."""
    base = [m for m in BASELINES if m in v]
    m = min(base, key=lambda b: v[b][f"d_{key}"])
    return m, v[m][f"d_{key}"], v[m][f"d_{key}_se"]


def goal_table(specs, view="sub") -> str:
    rows = ["| data | lowest TACF RMSE (closest baseline: Δ ± SE) | lowest DPSD W1 (closest: Δ ± SE, Hz) "
            "| \\|TACF\\|@20 ms within 0.05 (model − RT) | RMS Doppler spread within 10 % |",
            "| --- | --- | --- | --- | --- |"]
    for name, s in _sets(specs):
        v = s["views"][view]
        g = v["goals"]
        cells = []
        for key, low, beyond in (("rmse", "lowest_rmse", "rmse_beyond_se"), ("w1", "lowest_w1", "w1_beyond_se")):
            m, d, se = _closest(v, key)
            f = "{:+.3f}" if key == "rmse" else "{:+.1f}"
            verdict = "**yes**, beyond SE" if g[beyond] else ("yes, **not beyond SE**" if g[low] else "**no**")
            cells.append(f"{verdict}: {LABELS[m]} {_pm(d, se, f)}")
        p = v["proposed"]
        cells.append(f"{'yes' if g['tacf20_within_0.05'] else '**no**'}: {p['tacf20']:.3f} vs {v['rt']['tacf20']:.3f} "
                     f"({p['tacf20_minus_rt']:+.3f})")
        cells.append(f"{'yes' if g['dspread_within_10pct'] else '**no**'}: {p['dspread']:.0f} vs {v['rt']['dspread']:.0f} Hz "
                     f"({100 * p['dspread_rel_rt']:+.0f} %)")
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def _side(d: float, se: float) -> int:
    """d = baseline minus proposed (> 0: the proposed model is better): 0 better beyond the SE, 1 better within it,
    2 worse within it, 3 worse beyond it, 4 an exact tie."""
    if d == 0:
        return 4
    if d > 0:
        return 0 if d > se else 1
    return 3 if -d > se else 2


def goal_counts(specs, view="sub") -> str:
    """How many sets meet each goal (the README's "met in N of M"), and against each baseline in how many sets the
    proposed model is better beyond the SE / better within it / worse within it / worse beyond it. An exact tie is
    counted apart (it is neither better nor worse), and said only when there is one."""
    sets = list(_sets(specs))
    n = len(sets)
    count = {k: 0 for k in ("rmse_beyond_se", "lowest_rmse", "w1_beyond_se", "lowest_w1",
                            "tacf20_within_0.05", "dspread_within_10pct")}
    per_base = {b: {"rmse": [0] * 5, "w1": [0] * 5} for b in BASELINES}   # the buckets of _side, then ties
    for _, s in sets:
        v = s["views"][view]
        for k in count:
            count[k] += bool(v["goals"][k])
        for b in BASELINES:
            if b not in v:
                continue
            for key in ("rmse", "w1"):
                d, se = v[b][f"d_{key}"], v[b][f"d_{key}_se"]   # baseline minus proposed: > 0 the proposed is better
                per_base[b][key][_side(d, se)] += 1
    lines = [f"goals over {n} sets:",
             f"  lowest TACF RMSE beyond the SE: {count['rmse_beyond_se']} of {n} "
             f"(lowest, within the SE: {count['lowest_rmse'] - count['rmse_beyond_se']} more)",
             f"  lowest DPSD W1 beyond the SE: {count['w1_beyond_se']} of {n} "
             f"(lowest, within the SE: {count['lowest_w1'] - count['w1_beyond_se']} more)",
             f"  |TACF| at 20 ms within 0.05 of the RT: {count['tacf20_within_0.05']} of {n}",
             f"  RMS Doppler spread within 10 %: {count['dspread_within_10pct']} of {n}",
             "proposed against each baseline (better beyond the SE / better within it / worse within it / "
             "worse beyond it), sets:"]
    for b in BASELINES:
        parts = []
        for key, name in (("rmse", "TACF RMSE"), ("w1", "DPSD W1")):
            c = per_base[b][key]
            parts.append(f"{name} {c[0]} / {c[1]} / {c[2]} / {c[3]}" + (f" (ties {c[4]})" if c[4] else ""))
        lines.append(f"  {LABELS[b]}: " + ", ".join(parts))
    d = [(s["views"][view]["proposed_lidar"]["d_rmse"], s["views"][view]["proposed_lidar"]["d_rmse_se"])
         for _, s in sets if "proposed_lidar" in s["views"][view]]
    if d:
        lines.append(f"proposed, LiDAR placement minus proposed, TACF RMSE: {min(x for x, _ in d):+.3f} to "
                     f"{max(x for x, _ in d):+.3f}; beyond the SE: better in {sum(x < -e for x, e in d)}, "
                     f"worse in {sum(x > e for x, e in d)} of {len(d)}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sets", nargs="+", metavar="LABEL=error_table.json")
    ap.add_argument("--view", default="sub", choices=("sub", "one"), help="sub-band (200 MHz) or single frequency")
    ap.add_argument("--goals-only", action="store_true")
    a = ap.parse_args(argv)
    if not a.goals_only:
        print(model_table(a.sets, a.view))
        print()
    print(goal_table(a.sets, a.view))
    print()
    print(goal_counts(a.sets, a.view))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
