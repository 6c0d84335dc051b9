#include "solvers/inversion/grid.hpp"

#include <algorithm>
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
  y_.resize(req_.model->ny());  // (kept between samples: no allocation per sample)
  req_.model->outputs(q.data(), v.data(), a.data(), y_.data());
  tr.y.row(k) = y_.transpose();
  residual_max_ = std::max(residual_max_, residual);
  if (!in_window(t)) return;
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
  if (req_.model->constraint_count() > 0) {  // kinematic loops: closed along the trajectory?
    const Trajectory& tr = res_.trajectory;
    double c = 0, cv = 0;
    for (Eigen::Index k = 0; k < tr.samples(); ++k) {
      const auto e =
          req_.model->constraint_violation(tr.q.row(k).transpose(), tr.v.row(k).transpose());
      c = std::max(c, e[0]);
      cv = std::max(cv, e[1]);
    }
    s.extra["loop_closure_max"] = c;
    s.extra["loop_velocity_max"] = cv;
  }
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
    if (rep.ok && std::isfinite(window_from_ + window_to_)) {
      // Against the path in the window; outside it against the trajectory's own sensors.
      const Trajectory& tr = res_.trajectory;
      Mat Yd;
      double inside = 0, outside = 0;
      for (Eigen::Index k = 0; k < rep.sim.t.size() && k < tr.t.size(); ++k)
        for (size_t i = 0; i < req_.output_index.size(); ++i) {
          const int o = req_.output_index[i];
          if (in_window(tr.t[k])) {
            req_.path->eval(tr.t[k], 0, Yd);
            inside = std::max(inside, std::abs(rep.sim.y(k, o) - Yd(static_cast<int>(i), 0)));
          } else {
            outside = std::max(outside, std::abs(rep.sim.y(k, o) - tr.y(k, o)));
          }
        }
      rep.error_max = inside;
      s.extra["replay_deviation_outside_window"] = outside;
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

bool GridDriver::in_window(double t) const {
  const double eps = 1e-9 / req_.sample_rate;
  return t >= window_from_ - eps && t <= window_to_ + eps;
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
