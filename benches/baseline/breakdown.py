#!/usr/bin/env python3
"""Per-finger, per-frame-class and per-joint tables from per_joint.py's summary.json files.

    .venv/bin/python benches/baseline/breakdown.py .cache/per_joint/<run>/summary.json [...] [--runs base,dex]
        [--joints 8]

Per hand/mode: for the chosen runs (default teleopd `base` and `dex`), shape (tip / middle point, mm) and
pinch (error mm, success) per finger, shape and pinch per frame class of the human hand
(open / mid / fist / pinch), and the --joints joints where teleopd's and dex-retargeting's solutions differ
most (median |difference|, median signed difference teleopd - dex, share of frames at a limit).
"""
import argparse
import json


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("summaries", nargs="+")
    ap.add_argument("--runs", default="base,dex")
    ap.add_argument("--joints", type=int, default=8)
    ap.add_argument("--table", action="store_true",
                    help="one row per summary/hand/mode: teleopd (base) against dex-retargeting, and exit")
    ap.add_argument("--variants", default="",
                    help="with --table: also one column per named teleopd variant (shape / pinch / success)")
    a = ap.parse_args()
    if a.table:
        extra = [v for v in a.variants.split(",") if v]
        print("| sequence | side | hand, mode | teleopd shape / p90 / pinch mm, success | "
              "dex-retargeting | dex, coupled | " + " | ".join(extra) + (" |" if extra else ""))
        print("|---" * (6 + len(extra)) + "|")
        fmt = lambda r: "—" if r is None else (f"{r['shape_mm']:.2f} / {r['shape_p90_mm']:.1f} / "
                                                f"{r['pinch_mm']:.2f}, {r['pinch_success']}")
        for path in a.summaries:
            s = json.load(open(path))
            seq = s["sequence"].rsplit("/", 1)[-1].split(".")[0] + (f" @{s['rate']:g} Hz" if s["rate"] else "")
            for key, run in s["runs"].items():
                cells = [fmt(run.get("base")), fmt(run.get("dex")), fmt(run.get("dex_coupled"))]
                cells += [fmt(run.get(v)) for v in extra]
                print(f"| {seq} | {s['side']} | {key.replace('_', ', ')} | " + " | ".join(cells) + " |")
        return
    labels = a.runs.split(",")
    for path in a.summaries:
        s = json.load(open(path))
        print(f"## {s['sequence'].rsplit('/', 1)[-1]} {s['side']}{' ' + str(s['rate']) + ' Hz' if s['rate'] else ''}"
              f" — {s['frames']} frames, classes " + str({k: v for k, v in s.items() if k.startswith("classes")}))
        for key, run in s["runs"].items():
            print(f"\n### {key}")
            print("| finger | " + " | ".join(f"{l} tip / middle mm | {l} pinch mm (success, n)" for l in labels
                                             if l in run) + " |")
            print("|---" * (1 + 2 * sum(l in run for l in labels)) + "|")
            for f in ("thumb", "index", "middle", "ring", "little"):
                cells = []
                for l in labels:
                    if l not in run:
                        continue
                    d = run[l]["per_finger"][f]
                    cells.append(f"{d['tip_mm']:.1f} / {d['middle_mm']:.1f}")
                    cells.append("" if f == "thumb" else
                                 f"{d['pinch_mm']:.1f} ({d['pinch_success']}, {d['pinch_frames']})")
                print(f"| {f} | " + " | ".join(cells) + " |")
            print("\n| class | " + " | ".join(f"{l} shape / pinch mm (success)" for l in labels if l in run) + " |")
            print("|---" * (1 + sum(l in run for l in labels)) + "|")
            for c in ("open", "mid", "fist", "pinch"):
                cells = []
                for l in labels:
                    if l not in run:
                        continue
                    d = run[l]["per_class"].get(c)
                    cells.append("—" if d is None else
                                 f"{d['shape_mm']:.1f} / {d['pinch_mm']:.1f} ({d['pinch_success']}) n={d['frames']}")
                print(f"| {c} | " + " | ".join(cells) + " |")
            pj = run.get("base", {}).get("per_joint_vs_dex")
            if pj:
                top = sorted(pj.items(), key=lambda kv: -kv[1]["abs_diff_med"])[: a.joints]
                print("\n| joint | median abs diff rad | median teleopd - dex rad | at limit teleopd / dex |")
                print("|---|---|---|---|")
                for n, d in top:
                    print(f"| {n} | {d['abs_diff_med']:.3f} | {d['diff_med']:+.3f} | "
                          f"{d['at_limit_teleopd']} / {d['at_limit_dex']} |")
            if "j1_above_j2_share" in run.get("dex", {}):
                print(f"\ndex J1 > J2 + 0.05 rad (share of frames): {run['dex']['j1_above_j2_share']}; "
                      f"teleopd frames with lower shape error than dex: {run['base'].get('frames_better_than_dex')}")
        print()


if __name__ == "__main__":
    main()
