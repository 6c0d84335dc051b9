#!/usr/bin/env bash
# Installs the pinned uPlot (package.json + package-lock.json beside this script) into a build
# directory, never into the source tree, and prints the path of uplot's dist/ directory on stdout
# (npm's own output goes to stderr).
#
#   bash clients/report/fetch-uplot.sh BUILD_DIR      # e.g. build/report-npm
#
# It copies package.json and package-lock.json to BUILD_DIR and runs `npm ci` there; it skips npm
# when BUILD_DIR already has the same lock file installed (so a rebuild needs no network).
# Needs node/npm (Debian: apt-get install -y nodejs npm) and the npm registry.
#
# From CMake (clients/CMakeLists.txt), see embed.cmake for the whole recipe:
#   add_custom_command(OUTPUT ${dir}/node_modules/uplot/dist/uPlot.iife.min.js
#                             ${dir}/node_modules/uplot/dist/uPlot.min.css
#     COMMAND bash ${src}/fetch-uplot.sh ${dir}
#     DEPENDS ${src}/package.json ${src}/package-lock.json ${src}/fetch-uplot.sh VERBATIM)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
dir="${1:?usage: fetch-uplot.sh BUILD_DIR}"
mkdir -p "$dir"
dir="$(cd "$dir" && pwd)"
dist="$dir/node_modules/uplot/dist"
stamp="$dir/node_modules/.flexinv-lock"

if [[ -f "$dist/uPlot.iife.min.js" && -f "$dist/uPlot.min.css" && -f "$stamp" ]] \
   && cmp -s "$stamp" "$here/package-lock.json"; then
  echo "$dist"
  exit 0
fi

command -v npm >/dev/null || { echo "fetch-uplot.sh: npm not found (apt-get install -y nodejs npm)" >&2; exit 1; }
cp "$here/package.json" "$here/package-lock.json" "$dir/"
(cd "$dir" && npm ci --no-audit --no-fund --ignore-scripts --loglevel=error) >&2
for f in uPlot.iife.min.js uPlot.min.css; do
  [[ -s "$dist/$f" ]] || { echo "fetch-uplot.sh: $dist/$f missing after npm ci" >&2; exit 1; }
done
# Touch the outputs so that make/ninja see them newer than the lock file that triggered the rule.
touch "$dist/uPlot.iife.min.js" "$dist/uPlot.min.css"
cp "$here/package-lock.json" "$stamp"
echo "$dist"
