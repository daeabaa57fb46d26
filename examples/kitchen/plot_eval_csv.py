#!/usr/bin/env python3
"""Plot the success-rate curve of a policy::train_residual evaluation log (CSV) as an SVG.

    python3 examples/kitchen/plot_eval_csv.py kitchen_bcrl.csv --out curve.svg [--title TEXT]

Standard library only. The x axis is environment steps, the y axis the evaluation success rate
(0-100%); step 0 is BC alone. A dashed line marks BC alone's rate.
"""
import argparse
import csv
import sys


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("csv")
    ap.add_argument("--out", required=True)
    ap.add_argument("--title", default="BC+RL: evaluation success rate")
    a = ap.parse_args()
    with open(a.csv, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or "step" not in rows[0] or "success_rate" not in rows[0]:
        print(f"plot_eval_csv.py: {a.csv} is not a train_residual evaluation log (needs step, success_rate)",
              file=sys.stderr)
        return 2
    pts = [(float(r["step"]), 100.0 * float(r["success_rate"])) for r in rows]
    w, h, left, right, top, bottom = 640, 360, 60, 20, 40, 50
    max_x = max(p[0] for p in pts) or 1.0

    def sx(x: float) -> float:
        return left + (w - left - right) * x / max_x

    def sy(y: float) -> float:
        return top + (h - top - bottom) * (1.0 - y / 100.0)

    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">',
           f'<rect width="{w}" height="{h}" fill="white"/>',
           f'<text x="{w / 2}" y="22" text-anchor="middle" font-size="14">{a.title}</text>']
    for y in range(0, 101, 20):
        out.append(f'<line x1="{left}" y1="{sy(y):.1f}" x2="{w - right}" y2="{sy(y):.1f}" stroke="#ddd"/>')
        out.append(f'<text x="{left - 6}" y="{sy(y) + 4:.1f}" text-anchor="end">{y}%</text>')
    for i in range(6):
        x = max_x * i / 5
        out.append(f'<text x="{sx(x):.1f}" y="{h - bottom + 18}" text-anchor="middle">{int(x)}</text>')
    out.append(f'<text x="{w / 2}" y="{h - 10}" text-anchor="middle">environment steps</text>')
    out.append(f'<line x1="{left}" y1="{sy(pts[0][1]):.1f}" x2="{w - right}" y2="{sy(pts[0][1]):.1f}" '
               f'stroke="#888" stroke-dasharray="5,4"/>')
    out.append(f'<text x="{w - right}" y="{sy(pts[0][1]) - 6:.1f}" text-anchor="end" fill="#666">BC alone {pts[0][1]:.0f}%</text>')
    path = " ".join(f"{sx(x):.1f},{sy(y):.1f}" for x, y in pts)
    out.append(f'<polyline points="{path}" fill="none" stroke="#1f77b4" stroke-width="2"/>')
    for x, y in pts:
        out.append(f'<circle cx="{sx(x):.1f}" cy="{sy(y):.1f}" r="3.5" fill="#1f77b4"/>')
        out.append(f'<text x="{sx(x):.1f}" y="{sy(y) - 8:.1f}" text-anchor="middle" fill="#1f77b4">{y:.0f}</text>')
    out.append("</svg>")
    with open(a.out, "w") as f:
        f.write("\n".join(out) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
