#include "solvers/inversion/grid.hpp"

#include <cmath>

#include "problems/errors.hpp"
#include "solvers/simulation/replay.hpp"

namespace flexinv {

GridDriver::GridDriver(const Request& req, const std::string& method, Clock::time_point started)
    : req_(req), N_(req.samples()), started_(started) {
  res_.trajectory = Trajectory::for_model(*req.model, N_);
  Summary& s = res_.summary;
  s.method = method;
  s.outputs = req.outputs;
  s.t_start = req.t_start();
  s.t_end = req.t_start() + static_cast<double>(N_ - 1) / req.sample_rate;
  s.sample_rate_hz = req.sample_rate;
  s.samples = N_;
}

void GridDriver::record(Eigen::Index k, double t, const Vec& q, const Vec& v, const Vec& a,
                        const Vec& u, double residual, const Mat& Yd) {
  Trajectory& tr = res_.trajectory;
  tr.t[k] = t;
  tr.q.row(k) = q.transpose();
  tr.v.row(k) = v.transpose();
  tr.u.row(k) = u.transpose();
  tr.y.row(k) = req_.model->outputs(q, v, a).transpose();
  residual_max_ = std::max(residual_max_, residual);
  for (size_t i = 0; i < req_.output_index.size(); ++i)
    path_error_max_ = std::max(
        path_error_max_, std::abs(tr.y(k, req_.output_index[i]) - Yd(static_cast<int>(i), 0)));
}

InversionResult GridDriver::finish(const SolveControl& control, const ReplayInput& replay) {
  Summary& s = res_.summary;
  s.residual_max = residual_max_;
  s.path_error_max = path_error_max_;
  s.set_input_stats(res_.trajectory.u);
  s.solve_time_s = std::chrono::duration<double>(Clock::now() - started_).count();
  s.termination = Termination::converged;
  if (req_.replay) {
    ReplayReport rep;
    try {
      rep = flexinv::replay(*replay.model, replay.input, replay.q0, replay.v0, res_.trajectory.t,
                            *req_.path, req_.output_index, req_.replay_rtol, &control,
                            req_.replay_max_steps);
    } catch (const InfeasibleError& e) {  // the input between samples could not be rebuilt
      rep.ok = false;
      rep.message = std::string("the input between samples: ") + e.what();
    }
    s.replay_error_max = rep.ok ? rep.error_max : -1.0;  // −1: not available
    s.replay_time_s = rep.wall_time_s;
    if (!rep.ok) {
      s.termination = Termination::replay_failed;
      s.message = "replay failed: " + rep.message + (s.message.empty() ? "" : "; " + s.message);
    }
  }
  return std::move(res_);
}

InversionResult GridDriver::fail(Termination why, const std::string& message) {
  Summary& s = res_.summary;
  s.termination = why;
  s.message = message;
  s.solve_time_s = std::chrono::duration<double>(Clock::now() - started_).count();
  res_.trajectory = Trajectory::for_model(*req_.model, 0);
  return std::move(res_);
}

}  // namespace flexinv
