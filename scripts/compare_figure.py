#!/usr/bin/env python3
"""The figure of a `flexinv compare --csv` run: one chart per input with every method's input
(seed 002 Fig. 2a: the motor-angle commands of the rigid and the flexible inverse) and one chart
of every method's tracking error when its input drives the plant (Fig. 2b's residual vibration).

    python3 scripts/compare_figure.py COMPARE.csv -o FIGURE.html [--title TEXT]

The page is self-contained (data and drawing code inline, no network): open it in any browser.
Like flexinv's reports it sets <span id="flexinv-status"> to "ok charts=N expected=M" once every
chart is drawn, or to "error: ..." (tests/report_check.sh reads it).
"""
import argparse
import csv
import html
import json
import sys

PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>@TITLE@</title>
<style>
body { font: 14px sans-serif; margin: 20px; color: #222; }
.chart { margin: 10px 0 24px; }
.legend span { margin-right: 16px; }
svg { background: #fff; border: 1px solid #ccc; }
</style></head><body>
<h2>@TITLE@</h2>
<p>@SUBTITLE@</p>
<p>status: <span id="flexinv-status">drawing</span></p>
<div id="charts"></div>
<script>
const data = @DATA@;
const colors = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"];
const errors = [];
window.onerror = (m) => { errors.push(String(m)); };
function chart(title, unit, series) {
  const W = 900, H = 260, L = 70, R = 20, T = 20, B = 40;
  const t = data.t;
  let lo = Infinity, hi = -Infinity;
  for (const s of series) for (const y of s.y) { if (y < lo) lo = y; if (y > hi) hi = y; }
  if (!(hi > lo)) { hi = lo + 1; lo = lo - 1; }
  const pad = 0.05 * (hi - lo); lo -= pad; hi += pad;
  const t0 = t[0], t1 = t[t.length - 1];
  const X = (x) => L + (x - t0) / (t1 - t0) * (W - L - R);
  const Y = (y) => T + (hi - y) / (hi - lo) * (H - T - B);
  const ns = "http://www.w3.org/2000/svg";
  const svg = document.createElementNS(ns, "svg");
  svg.setAttribute("width", W); svg.setAttribute("height", H);
  const text = (x, y, s, anchor) => {
    const e = document.createElementNS(ns, "text");
    e.setAttribute("x", x); e.setAttribute("y", y); e.setAttribute("font-size", "11");
    e.setAttribute("text-anchor", anchor || "middle"); e.textContent = s; svg.appendChild(e);
  };
  for (let k = 0; k <= 5; ++k) {
    const yv = lo + (hi - lo) * k / 5, tv = t0 + (t1 - t0) * k / 5;
    text(L - 6, Y(yv) + 4, yv.toPrecision(3), "end");
    text(X(tv), H - B + 16, tv.toFixed(2), "middle");
  }
  text((L + W - R) / 2, H - 6, "t [s]");
  text(14, T + 10, unit, "start");
  series.forEach((s, i) => {
    const p = document.createElementNS(ns, "polyline");
    let pts = "";
    for (let k = 0; k < t.length; ++k) pts += X(t[k]).toFixed(1) + "," + Y(s.y[k]).toFixed(1) + " ";
    p.setAttribute("points", pts); p.setAttribute("fill", "none");
    p.setAttribute("stroke", colors[i % colors.length]); p.setAttribute("stroke-width", "1.5");
    if (s.dash) p.setAttribute("stroke-dasharray", "6 4");
    svg.appendChild(p);
  });
  const div = document.createElement("div"); div.className = "chart";
  const h = document.createElement("h3"); h.textContent = title; div.appendChild(h);
  const leg = document.createElement("div"); leg.className = "legend";
  series.forEach((s, i) => {
    const e = document.createElement("span"); e.style.color = colors[i % colors.length];
    e.textContent = "\\u2014 " + s.name; leg.appendChild(e);
  });
  div.appendChild(leg); div.appendChild(svg);
  document.getElementById("charts").appendChild(div);
  return 1;
}
let drawn = 0;
try {
  for (const c of data.charts) drawn += chart(c.title, c.unit, c.series);
} catch (e) { errors.push(String(e)); }
document.getElementById("flexinv-status").textContent = errors.length
  ? "error: " + errors.join("; ")
  : (drawn === data.charts.length ? "ok charts=" + drawn + " expected=" + data.charts.length
                                  : "error: drew " + drawn + " of " + data.charts.length);
</script></body></html>
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("csv", help="the CSV of flexinv compare --csv")
    ap.add_argument("-o", "--output", required=True, help="HTML file to write")
    ap.add_argument("--title", default="flexinv compare")
    a = ap.parse_args()
    try:
        with open(a.csv, newline="") as f:
            rows = list(csv.reader(f))
    except OSError as e:
        sys.exit(f"compare_figure: {a.csv}: {e.strerror}")
    if len(rows) < 3 or rows[0][0] != "t":
        sys.exit(f"compare_figure: {a.csv}: not a flexinv compare CSV (header starting with t, "
                 "then at least 2 rows expected)")
    head = rows[0]
    cols = {name: i for i, name in enumerate(head)}
    # Methods: the prefixes of <method>_error columns; inputs: <method>_<x> columns that are not
    # outputs (their desired value <x>_d exists), error or energy.
    methods = [c[: -len("_error")] for c in head if c.endswith("_error")]
    outputs = [c[: -len("_d")] for c in head if c.endswith("_d")]
    if not methods:
        sys.exit(f"compare_figure: {a.csv}: no <method>_error column")
    inputs = [c[len(methods[0]) + 1:] for c in head
              if c.startswith(methods[0] + "_") and c[len(methods[0]) + 1:] not in outputs
              and c not in (methods[0] + "_error", methods[0] + "_elastic_energy")]
    # Every 2nd row at most 2000 points per series keeps the page light.
    step = max(1, (len(rows) - 1) // 2000)
    body = rows[1::step]
    col = lambda name: [float(r[cols[name]]) for r in body]
    charts = []
    for u in inputs:
        charts.append({"title": "input " + u, "unit": u,
                       "series": [{"name": m, "y": col(m + "_" + u), "dash": i > 0}
                                  for i, m in enumerate(methods)]})
    charts.append({"title": "tracking error |y - y_d| when each input drives the plant",
                   "unit": "error", "series": [{"name": m, "y": col(m + "_error")} for m in methods]})
    data = {"t": col("t"), "charts": charts}
    subtitle = f"{a.csv}: methods {', '.join(methods)}; outputs {', '.join(outputs)}"
    page = (PAGE.replace("@TITLE@", html.escape(a.title))
            .replace("@SUBTITLE@", html.escape(subtitle))
            .replace("@DATA@", json.dumps(data).replace("</", "<\\/")))
    with open(a.output, "w") as f:
        f.write(page)
    print(f"compare_figure: {len(charts)} charts ({len(inputs)} inputs, the error) -> {a.output}")


if __name__ == "__main__":
    main()
