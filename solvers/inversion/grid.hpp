// The grid driver every inversion method fills: the request's uniform output grid, the trajectory
// sample by sample with its proof (the equation residual and the path error at every sample),
// progress and cancellation between samples, and at the end the summary and the replay — the
// model simulated forward under the computed input from the computed initial state.
#pragma once

#include <chrono>
#include <limits>
#include <string>

#include "problems/request.hpp"
#include "solvers/inversion/result.hpp"
#include "solvers/simulation/control.hpp"
#include "solvers/simulation/simulate.hpp"

namespace flexinv {

/// What the replay runs: the model (the request's, or the rigid one), the input between samples
/// and the initial state.
struct ReplayInput {
  const Model* model = nullptr;
  InputFunction input;
  Vec q0, v0;
};

class GridDriver {
 public:
  using Clock = std::chrono::steady_clock;
  /// `started`: when the solve began (the summary's solve time counts from it).
  GridDriver(const Request& req, const std::string& method, Clock::time_point started);

  const Request& request() const { return req_; }
  Eigen::Index samples() const { return N_; }
  double time(Eigen::Index k) const {
    return req_.t_start() + static_cast<double>(k) / req_.sample_rate;
  }

  /// step(k, t) for every sample from `first` on, in order; every 256 samples the control is
  /// checked (cancellation, time limit) and progress reported as the fraction `from` .. `to` of
  /// the method's stage.
  template <class Step>
  void run(const SolveControl& control, Step&& step, Eigen::Index first = 0, double from = 0,
           double to = 1) {
    for (Eigen::Index k = first; k < N_; ++k) {
      if (k % 256 == 0) {
        control.check();
        control.report(summary().method.c_str(),
                       from + (to - from) * static_cast<double>(k) / static_cast<double>(N_));
      }
      step(k, time(k));
    }
  }

  /// Records sample k: the state, the input and the sensors at (q, v, a); `residual` (max
  /// |equation residual| there, as the method evaluated it) and |y_sel − y_d| for the path values
  /// Yd(i, 0) go into the summary's maxima.
  void record(Eigen::Index k, double t, const Vec& q, const Vec& v, const Vec& a, const Vec& u,
              double residual, const Mat& Yd);

  /// A method that holds the path only on [from, to] (optimal: the output is free before and
  /// after the path window): the path error and the replay's error against the path are
  /// measured there, and elsewhere the replay is compared with the trajectory's own sensors
  /// (the summary's extra `replay_deviation_outside_window`). Call before record().
  void set_path_window(double from, double to) {
    window_from_ = from;
    window_to_ = to;
  }

  Trajectory& trajectory() { return res_.trajectory; }
  const Trajectory& trajectory() const { return res_.trajectory; }
  Summary& summary() { return res_.summary; }

  /// The summary completed (maxima, input statistics, solve time, converged), then the replay if
  /// the request asks for one (a replay that does not run through: replay_failed).
  InversionResult finish(const SolveControl& control, const ReplayInput& replay);
  /// A numerical failure: the summary with its termination and message, and no trajectory.
  InversionResult fail(Termination why, const std::string& message);

 private:
  Vec y_;  // record()'s sensors
  const Request& req_;
  Eigen::Index N_;
  Clock::time_point started_;
  InversionResult res_;
  double residual_max_ = 0, path_error_max_ = 0;
  double window_from_ = -std::numeric_limits<double>::infinity();
  double window_to_ = std::numeric_limits<double>::infinity();
  bool in_window(double t) const;
};

}  // namespace flexinv
