#include "solvers/inversion/method_optimal.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include "problems/errors.hpp"
#include "problems/path.hpp"
#include "problems/text.hpp"
#include "solvers/inversion/grid.hpp"
#include "solvers/inversion/method_rigid.hpp"
#include "solvers/inversion/transcription.hpp"

namespace flexinv {

namespace {

/// The rigid inverse at every point of the transcription (q = T q_r, …): the start, which meets
/// the servo constraint and the equations of the rigid model.
Mat rigid_start(const Request& req, const HermiteSimpson& nlp) {
  RigidInverse inv(req.model, req.output_index, req.path);
  const Mat& T = inv.rigid().embedding();
  const int n = nlp.nq(), m = nlp.nu();
  Mat rows(nlp.points(), nlp.block());
  Vec guess = inv.rigid().initial_q();
  for (int p = 0; p < nlp.points(); ++p) {
    const RigidPoint r = inv.at(nlp.point_time(p), guess);
    guess = r.q_r;
    rows.row(p).segment(0, n) = (T * r.q_r).transpose();
    rows.row(p).segment(n, n) = (T * r.v_r).transpose();
    rows.row(p).segment(2 * n, n) = (T * r.a_r).transpose();
    rows.row(p).segment(3 * n, m) = r.u.transpose();
  }
  return rows;
}

}  // namespace

std::vector<MethodLimit> OptimalMethod::limits() const {
  return {{EffectProperty::no_unique_inverse, false, "an inversion needs one input per motion",
           "use method rigid, which closes the gap, or remove the effect"},
          {EffectProperty::nonlinear, false,
           "the transcription's Newton steps (Ipopt) need smooth equations of motion",
           "remove the effect for the inversion, or use rigid"}};
}

std::vector<MethodOption> OptimalMethod::options() const {
  const double inf = std::numeric_limits<double>::infinity();
  using K = MethodOption::Kind;
  return {
      {"servo_whole_horizon", "",
       "servo constraint on the whole horizon, not only on the path window [0, T]", 0, 0, 1,
       K::boolean},
      {"rest_at_end", "", "rest (v = 0, a = 0) at the end of the horizon, as at its start", 1, 0, 1,
       K::boolean},
      {"hold_ends", "",
       "the outputs rest on the path's start and end at the horizon's ends (else anywhere)", 1, 0,
       1, K::boolean},
      {"servo_weight", "",
       "0: the servo constraint is hard; > 0: soft, w_y (1/T) ∫ |y - y_d|² dt on the window", 0, 0,
       inf},
      {"input_bound", "", "bound on every input, |u_i| <= input_bound (input units)", inf, 0, inf},
      {"effort_weight", "", "weight w_u of the input effort w_u (1/T) ∫ |u|² dt", 0, 0, inf},
      {"tol", "", "Ipopt's tolerance (tol and constr_viol_tol)", 1e-8, 1e-14, 1e-2},
      {"max_iterations", "", "Ipopt's iteration budget", 500, 1, 1e6, K::integer}};
}

double OptimalMethod::bytes_per_sample(const Request& req) const {
  // Two points per sample of w = 3 nq + nu unknowns; Ipopt holds the Jacobian, its KKT matrix
  // and MUMPS' factor of it. Measured (peak RSS less the process's 25 MB): 41 kB per sample for
  // the TEMSRAD link (w = 13), 52 kB for the Spong arm (w = 14); this estimate is 2.7-3x that.
  const double w = 3.0 * req.model->nq() + req.model->nu();
  return Method::bytes_per_sample(req) + 2 * w * 8.0 * (40 * w + 60);
}

InversionResult OptimalMethod::solve(const Request& req, const MethodOptions& opt,
                                     const SolveControl& control) const {
  GridDriver grid(req, name(), GridDriver::Clock::now());
  TranscriptionSettings s;
  s.servo_whole_horizon = opt.flag("servo_whole_horizon");
  s.rest_at_end = opt.flag("rest_at_end");
  s.hold_ends = opt.flag("hold_ends");
  s.servo_weight = opt.number("servo_weight");
  s.input_bound = opt.number("input_bound");
  s.effort_weight = opt.number("effort_weight");
  const double bound = s.input_bound;
  // A unique inverse (no degree of freedom) meets a bound or not: solved without it, and
  // refused naming the bound if its peak exceeds it (Ipopt's interior point would search the
  // empty set at length before it says so). The count is taken without the bound (a bound of 0
  // would fix the inputs).
  s.input_bound = std::numeric_limits<double>::infinity();
  HermiteSimpson nlp(req, s);
  if (!(std::isfinite(bound) && nlp.degrees_of_freedom() == 0)) nlp.set_input_bound(bound);
  s.input_bound = nlp.input_bound();
  if (!s.servo_whole_horizon) grid.set_path_window(0, req.path->duration());
  control.report(name().c_str(), 0);
  nlp.set_start(rigid_start(req, nlp));
  NlpOptions o;
  o.tol = o.constraint_tol = opt.number("tol");
  o.max_iterations = static_cast<int>(opt.integer("max_iterations"));
  o.iteration = [&](int iter, double, double) {
    control.check();
    control.report(name().c_str(), 0.9 * std::min(1.0, iter / 50.0));
    return true;
  };
  const NlpResult r = solve_nlp(nlp, o);
  Summary& sum = grid.summary();
  sum.extra["ipopt_iterations"] = r.iterations;
  sum.extra["objective"] = r.objective;
  sum.extra["constraint_violation"] = r.constraint_violation;
  sum.extra["points"] = nlp.points();
  using St = NlpResult::Status;
  if (r.status == St::infeasible) {
    std::string why = std::string(s.servo_weight > 0 ? "" : "the servo constraint, ") +
                      "the rest at the ends" + (s.hold_ends ? " on the path's ends" : "");
    if (std::isfinite(s.input_bound)) why += " and input_bound = " + num_text(s.input_bound);
    const bool no_room = !s.servo_whole_horizon && s.servo_weight == 0 &&
                         (req.pre_actuation == 0 || req.post_actuation == 0);
    throw InfeasibleError(
        req.origin + ": method optimal: no motion meets " + why + " together (" + r.message + ")" +
        (no_room ? "; the output is free only before and after the path window, and this request "
                   "has no pre_actuation or no post_actuation: a non-minimum-phase output needs "
                   "both to start and end at rest (try 0.5 s each)"
                 : ""));
  }
  if (r.status == St::iteration_limit)
    return grid.fail(Termination::step_limit, "optimal: " + r.message + " after " +
                                                  std::to_string(r.iterations) +
                                                  " iterations (raise optimal.max_iterations)");
  if (r.status != St::converged && r.status != St::acceptable)
    return grid.fail(Termination::no_convergence, "optimal: " + r.message);
  if (r.status == St::acceptable) sum.message = r.message;
  const Model& M = *req.model;
  const int n = M.nq(), m = M.nu();
  const Vec& x = r.x;
  if (std::isfinite(bound) && !std::isfinite(s.input_bound))
    for (int p = 0; p < nlp.points(); ++p)
      for (int i = 0; i < m; ++i)
        if (std::abs(x[nlp.at(p) + 3 * n + i]) > bound)
          throw InfeasibleError(req.origin + ": method optimal: input_bound = " + num_text(bound) +
                                " cannot hold: the servo constraint over the whole horizon "
                                "determines the input, and " +
                                M.inputs()[i] + " reaches " +
                                num_text(std::abs(x[nlp.at(p) + 3 * n + i])) + " at " +
                                time_text(nlp.point_time(p)) +
                                " (raise the bound, or hold the path on its window only)");
  auto point = [&](int p, int off, int len) -> Vec { return x.segment(nlp.at(p) + off, len); };
  Mat Yd;
  grid.run(control, [&](Eigen::Index k, double t) {
    const int p = static_cast<int>(2 * k);
    const Vec q = point(p, 0, n), v = point(p, n, n), a = point(p, 2 * n, n),
              u = point(p, 3 * n, m);
    req.path->eval(t, 0, Yd);
    grid.record(k, t, q, v, a, u, M.residual(t, q, v, a, u).cwiseAbs().maxCoeff(), Yd);
  });
  // The input between samples as the collocation has it: the quadratic through the node, the
  // midpoint and the next node.
  const double t0 = req.t_start(), h = 1.0 / req.sample_rate;
  const int intervals = (nlp.points() - 1) / 2;
  ReplayInput replay;
  replay.model = &M;
  replay.input = [&, t0, h, intervals, n](double t, double* out) {
    const int k = std::clamp(static_cast<int>(std::floor((t - t0) / h)), 0, intervals - 1);
    const double th = std::clamp((t - (t0 + k * h)) / h, 0.0, 1.0);
    const double l0 = 2 * (th - 0.5) * (th - 1), l1 = -4 * th * (th - 1), l2 = 2 * th * (th - 0.5);
    for (int i = 0; i < m; ++i)
      out[i] = l0 * x[nlp.at(2 * k) + 3 * n + i] + l1 * x[nlp.at(2 * k + 1) + 3 * n + i] +
               l2 * x[nlp.at(2 * k + 2) + 3 * n + i];
  };
  replay.q0 = point(0, 0, n);
  replay.v0 = point(0, n, n);
  return grid.finish(control, replay);
}

}  // namespace flexinv
