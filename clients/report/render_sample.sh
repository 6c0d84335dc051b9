#!/usr/bin/env bash
# Renders a report page for testing, doing what the C++ code does at run time: fills the three
# markers of template.html with uPlot's CSS, uPlot's JS and the report JSON.
#
#   bash clients/report/render_sample.sh [DATA.json] [OUT.html] [UPLOT_DIST_DIR]
#
# Defaults: DATA = sample_report.json beside this script, OUT = out/report_sample.html under the
# repository root, UPLOT_DIST_DIR = what fetch-uplot.sh prints for build/report-npm.
# Needs node (it also runs the npm install through fetch-uplot.sh when no dist dir is given).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
data="${1:-$here/sample_report.json}"
out="${2:-$root/out/report_sample.html}"
dist="${3:-}"
if [[ -z "$dist" ]]; then
  dist="$(bash "$here/fetch-uplot.sh" "$root/build/report-npm")"
fi
mkdir -p "$(dirname "$out")"
node - "$here/template.html" "$dist/uPlot.min.css" "$dist/uPlot.iife.min.js" "$data" "$out" <<'EOF'
const fs = require("fs");
const [tpl, css, js, data, out] = process.argv.slice(2);
let page = fs.readFileSync(tpl, "utf8");
const json = JSON.stringify(JSON.parse(fs.readFileSync(data, "utf8")))   // validates and compacts
  .replace(/<\//g, "<\\/");                                            // cannot close <script>
// Replace by function (no "$&" patterns) and the data last, as the C++ code does.
for (const [marker, text] of [["/*FLEXINV_UPLOT_CSS*/", fs.readFileSync(css, "utf8")],
                              ["/*FLEXINV_UPLOT_JS*/", fs.readFileSync(js, "utf8")],
                              ["/*FLEXINV_REPORT_DATA*/", json]]) {
  const i = page.indexOf(marker);
  if (i < 0) { console.error(`marker ${marker} not found in ${tpl}`); process.exit(1); }
  page = page.slice(0, i) + text + page.slice(i + marker.length);
}
fs.writeFileSync(out, page);
console.error(`${out}: ${fs.statSync(out).size} bytes`);
EOF
echo "$out"
