#!/usr/bin/env bash
# Opens a flexinv HTML report in headless chromium and checks the page's own status element.
#
#   bash tests/report_check.sh REPORT.html [--expect N] [--screenshot OUT.png]
#
# The page sets <span id="flexinv-status"> to "ok charts=N expected=M" when every chart it
# expects from its data has been drawn, or to "error: ..." listing every error (window.onerror,
# unhandled rejections, console.error, missing charts). This script exits 0 only if the status
# starts with "ok" and N == M (and N equals --expect when given). --screenshot also writes a PNG
# of the page at 1400x3000 (for documentation).
#
# Installs Debian's chromium when it is missing (as root).
set -euo pipefail

html="" expect="" shot=""
while [[ $# -gt 0 ]]; do
  case "$1" in
    --expect) expect="${2:?--expect needs a number}"; shift 2 ;;
    --screenshot) shot="${2:?--screenshot needs a file}"; shift 2 ;;
    -h|--help) sed -n '2,12p' "$0"; exit 0 ;;
    *) [[ -z "$html" ]] || { echo "report_check: one HTML file only" >&2; exit 2; }; html="$1"; shift ;;
  esac
done
[[ -n "$html" ]] || { echo "usage: report_check.sh REPORT.html [--expect N] [--screenshot OUT.png]" >&2; exit 2; }
[[ -f "$html" ]] || { echo "report_check: $html: no such file" >&2; exit 2; }
html="$(cd "$(dirname "$html")" && pwd)/$(basename "$html")"

browser="$(command -v chromium || command -v chromium-browser || true)"
if [[ -z "$browser" ]]; then
  echo "report_check: installing chromium" >&2
  export DEBIAN_FRONTEND=noninteractive
  apt-get -o DPkg::Lock::Timeout=300 install -y --no-install-recommends chromium >&2 || {
    apt-get -o DPkg::Lock::Timeout=300 update >&2
    apt-get -o DPkg::Lock::Timeout=300 install -y --no-install-recommends chromium >&2
  }
  browser="$(command -v chromium)"
fi

work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
# Own profile dir, no network use; virtual time lets the page's timers run before the DOM is dumped.
flags=(--headless --no-sandbox --disable-gpu --disable-dev-shm-usage --no-first-run
       --no-default-browser-check --disable-extensions --disable-background-networking
       --disable-component-update --disable-sync --metrics-recording-only --mute-audio
       "--user-data-dir=$work/profile" --virtual-time-budget=5000)
url="file://$html"

if ! timeout 120 "$browser" "${flags[@]}" --dump-dom "$url" >"$work/dom.html" 2>"$work/stderr"; then
  echo "report_check: chromium failed:" >&2; tail -20 "$work/stderr" >&2; exit 1
fi
status="$(sed -n 's/.*<span id="flexinv-status">\([^<]*\)<\/span>.*/\1/p' "$work/dom.html" | head -1 \
          | sed 's/&lt;/</g; s/&gt;/>/g; s/&quot;/"/g; s/&#39;/'"'"'/g; s/&amp;/\&/g')"
if [[ -z "$status" ]]; then
  echo "report_check: no #flexinv-status in the dumped DOM ($(wc -c <"$work/dom.html") bytes)" >&2
  tail -20 "$work/stderr" >&2
  exit 1
fi
echo "status: $status"

if [[ -n "$shot" ]]; then
  mkdir -p "$(dirname "$shot")"
  shot="$(cd "$(dirname "$shot")" && pwd)/$(basename "$shot")"
  timeout 120 "$browser" "${flags[@]}" --hide-scrollbars --window-size=1400,3000 \
    "--screenshot=$shot" "$url" >/dev/null 2>>"$work/stderr" || { echo "report_check: screenshot failed" >&2; exit 1; }
  echo "screenshot: $shot ($(wc -c <"$shot") bytes)"
fi

charts="$(sed -n 's/.* charts=\([0-9]*\).*/\1/p' <<<"$status")"
expected="$(sed -n 's/.* expected=\([0-9]*\).*/\1/p' <<<"$status")"
case "$status" in
  ok*) ;;
  *) echo "report_check: FAIL: page reports: $status" >&2; exit 1 ;;
esac
if [[ -z "$charts" || -z "$expected" || "$charts" != "$expected" ]]; then
  echo "report_check: FAIL: charts=${charts:-?} but expected=${expected:-?}" >&2; exit 1
fi
if [[ -n "$expect" && "$charts" != "$expect" ]]; then
  echo "report_check: FAIL: charts=$charts, --expect $expect" >&2; exit 1
fi
echo "report_check: ok ($charts charts)"
