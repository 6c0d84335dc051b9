# Sourced by the solve benchmarks (lambda_bench.sh, sawyer_bench.sh, optimal_bench.sh): request
# copies with absolute model paths and the replay off, and the best solve time of REPEATS runs.
#   bench_request SRC DST [EXTRA_LINE]     copy SRC to DST so that it runs from anywhere, replay off
#   best_solve_json FLEXINV REQUEST REPEATS  sets BEST (best solve_s) and JSON (the last summary)
#   best_solve FLEXINV REQUEST REPEATS     prints "best_solve_s extra" (bvp nodes or Ipopt iterations)
bench_request() {
  sed -e "s|\.\./models/|$(pwd)/examples/models/|" "$1" > "$2"
  echo "options: {replay: false}" >> "$2"
  if [ -n "${3:-}" ]; then echo "$3" >> "$2"; fi
}
best_solve_json() {
  BEST=1e9
  for _ in $(seq "$3"); do
    JSON=$("$1" solve --json "$2")
    BEST=$(/usr/bin/python3 -c "import json,sys; d=json.loads(sys.argv[1]); assert d['status']=='ok', d['message']; print(min(float(sys.argv[2]), d['timings']['solve_s']))" "$JSON" "$BEST")
  done
}
best_solve() {
  best_solve_json "$@"
  echo "$BEST $(/usr/bin/python3 -c "import json,sys; e=json.loads(sys.argv[1]).get('extra', {}); print(int(e.get('bvp_nodes', e.get('ipopt_iterations', 0))))" "$JSON")"
}
