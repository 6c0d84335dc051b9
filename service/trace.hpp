// Latency trace points of one request's way through the service (docs/service.md, *Tracing a
// request*): with FLEXINV_TRACE=DIR in the environment, every process — client, server, worker —
// appends "<CLOCK_MONOTONIC ns> <point> <request id>" lines to DIR/<pid>.trace (the clock is the
// same in every process of the machine); `scripts/trace_requests.py DIR` lines them up per request.
// Without it a trace point is one branch on a flag read once.
#pragma once

#include <string>

namespace flexinv::service {

/// Whether FLEXINV_TRACE names a directory (read once per process).
bool tracing();
/// Appends one line for `point` of request `request_id` (no-op unless tracing()).
void trace_point(const char* point, const std::string& request_id);
/// The same for a point passed earlier, at `at_ns` (trace_now()), before its request was known.
void trace_point(const char* point, const std::string& request_id, long long at_ns);
/// CLOCK_MONOTONIC in ns if tracing(), else 0.
long long trace_now();

}  // namespace flexinv::service
