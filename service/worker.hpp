// One solve in a worker process: whatever a request does to the process that solves it — a crash,
// an abort, memory beyond the budget, a hang past its time limit — ends the worker, not the
// server. The server parses and checks the request (bounded by problems/limits.hpp), forks, and
// the child inverts it and sends back progress and the result through a pipe, then exits (so a
// large solve's memory goes back to the system with it). The child's address space is limited
// to its size at the fork plus the memory budget: an allocation beyond fails in the child.
#pragma once

#include <atomic>
#include <chrono>
#include <exception>
#include <functional>
#include <string>

#include "problems/request.hpp"
#include "service/codec.hpp"
#include "solvers/inversion/result.hpp"

namespace flexinv::service {

struct WorkerOutcome {
  /// "solved" (summary and table are set: the Summary says whether it is usable); a reply
  /// status: "invalid", "infeasible", "timeout", "cancelled", "failed" (message complete); or
  /// "crashed" (the worker ended without an answer: `message` says how, e.g. "the solve ended its
  /// worker process by signal 11 (Segmentation fault)").
  std::string status;
  std::string message;
  Summary summary;
  Table2D table;
};

struct WorkerControl {
  const std::atomic<bool>* cancel = nullptr;  ///< the worker is killed when it turns true
  std::chrono::steady_clock::time_point deadline;
  std::function<void(const std::string& stage, double fraction)> progress;
  double memory_bytes = 0;  ///< address space granted beyond the fork's, 0 = unlimited
};

/// The outcome of a thrown exception (InputError → "invalid", InfeasibleError → "infeasible",
/// CancelledError → "timeout"/"cancelled", bad_alloc and the rest → "failed"): the one mapping
/// of errors to reply statuses, for the worker and for the server's own parsing.
WorkerOutcome outcome_of(std::exception_ptr error, double memory_bytes);

/// Inverts `req` in a forked child; never throws for anything the child does.
WorkerOutcome solve_in_worker(const Request& req, const WorkerControl& control);
/// The same in the calling thread (`serve --isolation thread`): faster, but a crash in the solve
/// ends the process.
WorkerOutcome solve_in_thread(const Request& req, const WorkerControl& control);

}  // namespace flexinv::service
