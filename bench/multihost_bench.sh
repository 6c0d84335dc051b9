#!/bin/bash
# Throughput across hosts (#22): a batch of N small requests (Spong arm, rigid, 401 samples)
# from one host to 1, 2 and 3 server hosts (one `flexinv serve --workers 1` per host, network
# namespaces of this machine: scripts/netns-lab; discovery through Fast DDS's discovery server on
# the client's host). Baselines in the same run: the same batch to one server on loopback (shared
# memory, this host's default) and to one server with as many workers as the machine has cores.
# Needs root. Prints a markdown table of requests/s and the ratios to one server host.
#
#   bash bench/multihost_bench.sh [BUILD_DIR] [N]      (defaults: build, 1000)
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
build=${1:-$here/build}
n=${2:-1000}
bin=$build/clients/flexinv
lab=$here/scripts/netns-lab
dom=129
work=$(mktemp -d /tmp/flexinv_multihost_bench.XXXX)
name=fxbench
net=129
trap '"$lab" down $name >/dev/null 2>&1 || true; pkill -f "flexinv serve --domain $dom" || true; rm -rf "$work"' EXIT

# the jobs: N durations of one rest-to-rest move
{
  echo "request:"
  echo "  model: $here/examples/models/spong_2link.yaml"
  echo "  method: rigid"
  echo "  output: [x_tip, y_tip]"
  echo "  path: {type: rest_to_rest, start: [1.5, 0.2], end: [1.0, 0.8], duration: 2.0}"
  echo "  sample_rate: 200"
  echo "grid:"
  printf "  path.duration: ["
  for ((i = 0; i < n; ++i)); do printf "%s%s" "$([ $i -gt 0 ] && echo ', ')" "$(awk -v i=$i 'BEGIN{printf "%.4f", 1.0 + 0.001 * i}')"; done
  echo "]"
} >"$work/jobs.yaml"

"$lab" up $name 4 $net >/dev/null
a() { "$lab" addr $name "$1" $net; }
ds="$(a 0):11811"
"$lab" exec $name 0 fast-discovery-server -i 0 -l "$(a 0)" -p 11811 >"$work/ds.log" 2>&1 &
disown  # (ended by `netns-lab down` at exit)
sleep 0.5

rate() {  # the batch's requests/s from its JSON
  /usr/bin/python3 -c 'import json,sys; t=open(sys.argv[1]).read(); j=json.loads(t[t.index("{"):]); assert j["computed"]==int(sys.argv[2]) and j["failed"]==0, j; print("%.0f %.2f %s" % (j["requests_per_s"], j["elapsed_s"], ",".join("%s:%d" % kv for kv in sorted(j["per_server"].items()))))' "$1" "$n"
}

wait_serving() { for _ in $(seq 200); do grep -q "serving on domain" "$1" && return 0; sleep 0.05; done; cat "$1"; return 1; }

declare -A result
run_hosts() {  # $1 = number of server hosts
  local k=$1 pids=()
  for ((h = 1; h <= k; ++h)); do
    "$lab" exec $name $h "$bin" serve --domain $dom --workers 1 --queue 1000 --id "host$h" \
      --address "$(a $h)" --discovery-server "$ds" --quiet >"$work/srv$h.log" 2>&1 &
    pids+=($!)
  done
  for ((h = 1; h <= k; ++h)); do wait_serving "$work/srv$h.log"; done
  rm -f "$work/lab.db"*
  "$lab" exec $name 0 "$bin" batch "$work/jobs.yaml" --store "$work/lab.db" --domain $dom \
    --address "$(a 0)" --discovery-server "$ds" --servers "$k" --json --timeout 600 >"$work/batch$k.json" 2>"$work/batch$k.log"
  result[$k]=$(rate "$work/batch$k.json")
  kill "${pids[@]}" 2>/dev/null || true
  wait "${pids[@]}" 2>/dev/null || true
}

run_local() {  # $1 = workers of one server on loopback
  local w=$1
  "$bin" serve --domain $dom --workers "$w" --queue 1000 --id "local$w" --quiet >"$work/local$w.log" 2>&1 &
  local pid=$!
  wait_serving "$work/local$w.log"
  rm -f "$work/lab.db"*
  "$bin" batch "$work/jobs.yaml" --store "$work/lab.db" --domain $dom --json --timeout 600 \
    >"$work/local$w.json" 2>"$work/local$w.blog"
  result[local$w]=$(rate "$work/local$w.json")
  kill $pid; wait $pid 2>/dev/null || true
}

run_local 1
for k in 1 2 3; do run_hosts $k; done
cores=$(nproc)
run_local "$cores"

r1=$(echo "${result[1]}" | cut -d' ' -f1)
echo "## batch of $n small requests (Spong arm, rigid, 401 samples), $(date -u +%F), $cores cores"
echo
echo "| configuration | requests/s | wall [s] | replies per server | ratio to 1 host |"
echo "|---|---|---|---|---|"
row() {
  read -r rps wall per <<<"$2"
  echo "| $1 | $rps | $wall | $per | $(awk -v a="$rps" -v b="$r1" 'BEGIN{printf "%.2f", a/b}') |"
}
row "1 server on loopback (shared memory), 1 worker" "${result[local1]}"
row "1 server host, 1 worker (UDP between namespaces)" "${result[1]}"
row "2 server hosts, 1 worker each" "${result[2]}"
row "3 server hosts, 1 worker each" "${result[3]}"
row "1 server on loopback, $cores workers" "${result[local$cores]}"
