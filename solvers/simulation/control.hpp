// Progress, cancellation and time limits for long solves. A solver calls `check()` at safe points
// (between samples, between integrator output intervals) and `report()` as it advances; the
// service polls the last report to publish progress at a fixed cadence.
#pragma once

#include <atomic>
#include <chrono>
#include <functional>
#include <string>

#include "problems/errors.hpp"

namespace flexinv {

struct SolveControl {
  using Clock = std::chrono::steady_clock;
  /// Called with a stage name ("rigid", "replay", ...) and the fraction done in it.
  std::function<void(const char* stage, double fraction)> progress;
  /// A solver's own log, line by line (Ipopt's iterations for `optimal`): `flexinv solve
  /// --verbose` prints it on stderr; unset, solvers keep it to themselves.
  std::function<void(const std::string& line)> log;
  const std::atomic<bool>* cancel = nullptr;
  Clock::time_point deadline = Clock::time_point::max();

  void report(const char* stage, double fraction) const {
    if (progress) progress(stage, fraction);
  }
  /// Throws CancelledError when cancelled or past the deadline.
  void check() const {
    if (cancel && cancel->load(std::memory_order_relaxed))
      throw CancelledError("cancelled by request", false);
    if (deadline != Clock::time_point::max() && Clock::now() > deadline)
      throw CancelledError("time limit exceeded", true);
  }
};

}  // namespace flexinv
