#!/usr/bin/env python3
"""Lines up the latency trace points of requests (FLEXINV_TRACE=DIR, service/trace.hpp).

    FLEXINV_TRACE=/tmp/tr build/bench/flexinv_service_bench build/clients/flexinv --only overhead
    /usr/bin/python3 scripts/trace_requests.py /tmp/tr [--last N] [--min-us T]

Every process (client, server, worker) wrote "<CLOCK_MONOTONIC ns> <point> <request id>" lines
to DIR/<pid>.trace. Per request (the worker's and WorkerPool's lines name it "request <id>"),
its points in time order; then, over the requests that went from c.send to c.return, the median
and 90th percentile of each step between consecutive points. Requests whose c.send→c.return took
less than --min-us are left out (e.g. to keep only the large ones of a mixed run).
"""
import argparse
import glob
import os
import statistics
import sys


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dir")
    ap.add_argument("--last", type=int, default=0, help="only the last N complete requests")
    ap.add_argument("--min-us", type=float, default=0.0)
    a = ap.parse_args()
    files = glob.glob(os.path.join(a.dir, "*.trace"))
    if not files:
        sys.exit(f"trace_requests: no *.trace files in {a.dir} (was FLEXINV_TRACE={a.dir} set?)")
    events = {}
    for f in files:
        with open(f) as fh:
            for n, line in enumerate(fh, 1):
                parts = line.split(None, 2)
                if len(parts) < 3:
                    continue  # (a line cut by a killed process)
                t, point, rid = int(parts[0]), parts[1], parts[2].strip()
                if rid.startswith("request "):
                    rid = rid[len("request "):]
                events.setdefault(rid, []).append((t, point))
    complete = []
    for rid, ev in events.items():
        ev.sort()
        points = [p for _, p in ev]
        if "c.send" not in points or "c.return" not in points:
            continue
        t0 = next(t for t, p in ev if p == "c.send")
        t1 = max(t for t, p in ev if p == "c.return")
        if (t1 - t0) / 1e3 < a.min_us:
            continue
        complete.append((t0, rid, [(t, p) for t, p in ev if t0 <= t <= t1]))
    complete.sort()
    if a.last:
        complete = complete[-a.last:]
    if not complete:
        sys.exit("trace_requests: no request traced from c.send to c.return")
    steps = {}
    order = []
    totals = []
    for _, rid, ev in complete:
        for (ta, pa), (tb, pb) in zip(ev, ev[1:]):
            key = f"{pa} -> {pb}"
            if key not in steps:
                steps[key] = []
                order.append(key)
            steps[key].append((tb - ta) / 1e3)
        totals.append((ev[-1][0] - ev[0][0]) / 1e3)
    print(f"{len(complete)} requests traced from c.send to c.return; steps in microseconds")
    print(f"{'step':34s} {'median':>10s} {'p90':>10s} {'requests':>9s}")
    for key in order:
        v = sorted(steps[key])
        p90 = v[min(len(v) - 1, int(0.9 * len(v)))]
        print(f"{key:34s} {statistics.median(v):10.1f} {p90:10.1f} {len(v):9d}")
    print(f"{'c.send -> c.return':34s} {statistics.median(totals):10.1f}")


if __name__ == "__main__":
    main()
