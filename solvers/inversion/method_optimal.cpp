#include "solvers/inversion/method_optimal.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include <yaml-cpp/yaml.h>

#include "problems/errors.hpp"
#include "problems/path.hpp"
#include "problems/text.hpp"
#include "solvers/inversion/grid.hpp"
#include "solvers/inversion/method.hpp"
#include "solvers/inversion/method_rigid.hpp"
#include "solvers/inversion/optimal_spline.hpp"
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

/// The smoothing's per-input rate weights (`smoothing` = f), the model linearised at the rigid
/// inverse's start (at rest at the path's start).
std::vector<double> smoothing_of(const Request& req, double f) {
  if (f <= 0) return {};
  RigidInverse inv(req.model, req.output_index, req.path);
  const RigidPoint r = inv.at(req.t_start(), inv.rigid().initial_q());
  const Model& M = *req.model;
  return smoothing_weights(M, elastic_stiffness_of(M, req.origin), req.t_start(),
                           inv.rigid().embedding() * r.q_r, r.u, f);
}

/// The start from `dae` (servo constraint on the whole horizon: the unique minimum-phase inverse)
/// or `bvp` (on the window: stable inversion is feasible for it), solved at twice the sample
/// rate so that its samples are the transcription's points (a at each from the equations of
/// motion); empty where the method refuses the request or fails. Nonlinear models only: a QP
/// takes one step from anywhere.
Mat method_start(const Request& req, const HermiteSimpson& nlp, const TranscriptionSettings& s,
                 const SolveControl& control, std::string* from) {
  if (nlp.is_qp() || s.servo_weight > 0) return {};
  Request r = req;
  r.method = s.servo_whole_horizon ? "dae" : "bvp";
  r.method_options.reset();
  r.replay = false;
  r.sample_rate = 2 * req.sample_rate;
  // Worth it only when cheap: dae and bvp take 0.01-0.2 s where they apply (the flexible 2-link
  // tip 0.11 s, the Sawyer's hand 0.06 s), bvp failing on a large motion of the flexible 2-link
  // arm took 7 s, and on the lambda robot it needs 0.2 s for a third of seed 000's line and fails
  // on the whole one after 2.5 min; so at most 0.5 s, then the rigid start.
  SolveControl budget = control;
  budget.deadline =
      std::min(control.deadline, SolveControl::Clock::now() + std::chrono::milliseconds(500));
  try {
    const CheckedMethod m = check_method(r);
    const InversionResult inv = m.method->solve(r, m.options, budget);
    const Trajectory& tr = inv.trajectory;
    if (!inv.summary.usable() || tr.samples() != nlp.points()) return {};
    const Model& M = *req.model;
    const int n = nlp.nq();
    Mat rows(nlp.points(), nlp.block());
    Mat A;
    for (int p = 0; p < nlp.points(); ++p) {
      const Vec q = tr.q.row(p).transpose(), v = tr.v.row(p).transpose(),
                u = tr.u.row(p).transpose();
      // r(q, v, a, u) = M a + …: a = −M⁻¹ r(q, v, 0, u) (exact for a residual affine in a).
      M.residual_jacobians(tr.t[p], q, v, Vec::Zero(n), u, nullptr, nullptr, &A, nullptr);
      const Vec a = -A.lu().solve(M.residual(tr.t[p], q, v, Vec::Zero(n), u));
      rows.row(p) << q.transpose(), v.transpose(), a.transpose(), u.transpose();
    }
    if (!rows.allFinite()) return {};
    *from = r.method;
    return rows;
  } catch (const InputError&) {  // refused (a non-minimum-phase output for dae, …): rigid
    return {};
  } catch (const InfeasibleError&) {
    return {};
  } catch (const CancelledError&) {
    control.check();  // the caller's cancel or deadline: rethrown
    return {};        // the start's own budget
  }
}

/// The request on the collocation grid: its own (rate 0), or every r-th of its samples
/// (`collocation_rate`), with the path window and the horizon's ends on nodes; InputError
/// naming the rate otherwise.
Request collocation_request(const Request& req, double rate) {
  if (rate == 0 || rate == req.sample_rate) return req;
  const std::string what = req.origin + ": optimal.collocation_rate = " + num_text(rate) + ": ";
  const double r = req.sample_rate / rate;
  if (rate > req.sample_rate || std::abs(r - std::round(r)) > 1e-9 * r)
    throw InputError(what + "must divide the sample_rate (" + num_text(req.sample_rate) +
                     " Hz) into a whole number of samples per interval");
  auto on_nodes = [&](double t) { return std::abs(t * rate - std::round(t * rate)) < 1e-9; };
  if (!on_nodes(req.pre_actuation) || !on_nodes(req.path->duration()) ||
      !on_nodes(req.post_actuation))
    throw InputError(what +
                     "the path window and the horizon's ends must be on its nodes: "
                     "pre_actuation, the path's duration and post_actuation must be "
                     "multiples of 1/collocation_rate (" +
                     num_text(1 / rate) + " s; the path's is " + num_text(req.path->duration()) +
                     (on_nodes(req.path->duration())
                          ? ")"
                          : ": a line, circle or figure_eight can be given its duration: "
                            "instead of max_speed:)"));
  Request c = req;
  c.sample_rate = rate;
  return c;
}

/// The servo constraint softened for the feasibility check of bounded requests, and the path
/// error (relative to path_scale) above which the hard constraint is taken to be infeasible.
/// Where a bound allows the path, the soft solution leaves it by ~1e-8 of its range (TEMSRAD
/// tip: 6e-8 rad); where it does not, by percent (3e-2 rad with |tau| <= 0.05).
constexpr double kPhaseOneWeight = 1e6;
constexpr double kPhaseOneTolerance = 1e-4;

/// The largest |y_d(t) − y_d(0)| on the path (1 if it does not move).
double path_scale(const Request& req) {
  double s = 0;
  Mat Y0, Y;
  req.path->eval(0, 0, Y0);
  const double T = req.path->duration();
  for (int k = 0; k <= 200; ++k) {
    req.path->eval(T * k / 200, 0, Y);
    s = std::max(s, (Y - Y0).cwiseAbs().maxCoeff());
  }
  return s > 0 ? s : 1;
}

/// max |y_sel − y_d| on the points of the servo constraint, and where.
double window_path_error(const Request& req, const HermiteSimpson& nlp, const Vec& x,
                         double* t_worst) {
  const Model& M = *req.model;
  const int n = nlp.nq();
  double worst = 0;
  Mat Yd;
  for (int p = 0; p < nlp.points(); ++p) {
    if (!nlp.servo_at(p)) continue;
    const Vec z = x.segment(nlp.at(p), 3 * n);
    const Vec y = M.outputs(z.head(n), z.segment(n, n), z.tail(n));
    req.path->eval(nlp.point_time(p), 0, Yd);
    for (size_t j = 0; j < req.output_index.size(); ++j) {
      const double e = std::abs(y[req.output_index[j]] - Yd(static_cast<Eigen::Index>(j), 0));
      if (e > worst) worst = e, *t_worst = nlp.point_time(p);
    }
  }
  return worst;
}

/// "input_bound = 0.05, sensor_bounds eps_base in [-2e-4, 2e-4]" for messages.
std::string bounds_text(const Request& req, const TranscriptionSettings& s) {
  std::string t;
  auto add = [&](const std::string& x) { t += (t.empty() ? "" : ", ") + x; };
  if (std::isfinite(s.input_bound)) add("input_bound = " + num_text(s.input_bound));
  for (size_t i = 0; i < s.saturation.size(); ++i)
    if (std::isfinite(s.saturation[i]))
      add("the actuator_saturation of " + req.model->inputs()[i] + " (" +
          num_text(s.saturation[i]) + ")");
  if (std::isfinite(s.input_rate_bound)) add("input_rate_bound = " + num_text(s.input_rate_bound));
  for (const SensorBound& b : s.sensor_bounds)
    add("the bound on " + req.model->sensors()[b.sensor].name + " (" + num_text(b.lo) + " .. " +
        num_text(b.hi) + ")");
  return t;
}

/// `s` with every bound 1e-6 of its width tighter: x touches a bound of s where it breaks these.
TranscriptionSettings shrunk(TranscriptionSettings s) {
  const double f = 1 - 1e-6;
  s.input_bound *= f;
  for (double& l : s.saturation) l *= f;
  s.input_rate_bound *= f;
  for (SensorBound& b : s.sensor_bounds) {
    const double c = 0.5 * (b.lo + b.hi), r = 0.5 * (b.hi - b.lo) * f;
    b.lo = c - r, b.hi = c + r;
  }
  return s;
}

/// The first bound of `s` that x breaks ("tau reaches 2.64 at 0.3 s"), or "".
std::string first_broken_bound(const Request& req, const TranscriptionSettings& s,
                               const HermiteSimpson& nlp, const Vec& x) {
  const Model& M = *req.model;
  const int n = nlp.nq(), m = nlp.nu();
  auto at = [&](const std::string& what, double v, double t) {
    return what + " reaches " + num_text(v) + " at " + time_text(t);
  };
  for (int p = 0; p < nlp.points(); ++p) {
    for (int i = 0; i < m; ++i) {
      const double u = x[nlp.at(p) + 3 * n + i];
      if (std::abs(u) > s.bound_of(i)) return at(M.inputs()[i], u, nlp.point_time(p));
    }
    if (s.sensor_bounds.empty()) continue;
    const Vec z = x.segment(nlp.at(p), 3 * n);
    const Vec y = M.outputs(z.head(n), z.segment(n, n), z.tail(n));
    for (const SensorBound& b : s.sensor_bounds)
      if (y[b.sensor] < b.lo || y[b.sensor] > b.hi)
        return at(M.sensors()[b.sensor].name, y[b.sensor], nlp.point_time(p));
  }
  if (std::isfinite(s.input_rate_bound))
    for (int k = 0; k < (nlp.points() - 1) / 2; ++k)
      for (int l = 0; l < 3; ++l)
        for (int i = 0; i < m; ++i) {
          const double r = nlp.input_rate(x, k, l, i);
          if (std::abs(r) > s.input_rate_bound)
            return at("the rate of " + M.inputs()[i], r, nlp.point_time(2 * k + l));
        }
  return "";
}

}  // namespace

std::vector<MethodLimit> OptimalMethod::limits() const {
  return {{EffectProperty::no_unique_inverse, false, "an inversion needs one input per motion",
           "use method rigid, which closes the gap, or remove the effect"}};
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
      {"input_rate_bound", "",
       "bound on every input's rate, |du_i/dt| <= input_rate_bound (input units per s)", inf, 0,
       inf},
      {"sensor_bounds", "",
       "bounds on sensors at every point: {name: b} for |y| <= b, or {name: [lo, hi]} (sensor "
       "units), e.g. {eps_base: 2.0e-4}",
       0, 0, 0, K::sensor_bounds},
      {"effort_weight", "", "weight w_u of the input effort w_u (1/T) ∫ |u|² dt", 0, 0, inf},
      {"rate_weight", "", "weight w_r of the input rate w_r (1/T) ∫ |du/dt|² dt", 0, 0, inf},
      {"smoothing", "",
       "the least energy's smoothing: a rate term that costs an input oscillating at w "
       "smoothing (w/w_c)² of its elastic energy, w_c the model's highest mode (0: none; the bare "
       "least energy then has near-impulses outside the path window)",
       1, 0, 1e6},
      {"vibration_weight", "",
       "weight w_v of the residual vibration after the path, w_v (1/T) ∫_T^end |y - y_d(T)|² dt", 0,
       0, inf},
      {"exact_hessian", "",
       "nonlinear models: Ipopt with the exact Hessian of the Lagrangian (else its limited-memory "
       "approximation)",
       0, 0, 1, K::boolean},
      {"tol", "",
       "Ipopt's optimality tolerance (tol; constr_viol_tol is the smaller of it and 1e-8); spline: "
       "NLopt's relative tolerance on the coefficients is 1e-2 of it",
       1e-6, 1e-14, 1e-2},
      {"max_iterations", "", "Ipopt's iteration budget; spline: NLopt's simulation budget", 500, 1,
       1e6, K::integer},
      {"parametrisation",
       "",
       "transcription (Hermite-Simpson, Ipopt) or spline (the input as cubic B-splines, the motion "
       "simulated with sensitivities, NLopt SLSQP: fast on linear models, the path within a band)",
       0,
       0,
       0,
       K::choice,
       {"transcription", "spline"}},
      {"spline_coefficients", "", "spline: B-spline coefficients per input", 40, 4, 400,
       K::integer},
      {"collocation_rate", "",
       "transcription: the collocation grid's rate [Hz] (0: the sample_rate); it must divide "
       "the sample_rate with the path window and the horizon's ends on its nodes; the samples "
       "between nodes are the collocation's Hermite interpolation",
       0, 0, inf},
      {"path_tolerance", "",
       "spline with a hard servo constraint: |y - y_d| <= path_tolerance on every sample of the "
       "window (output units; 0: 1e-3 of the path's range)",
       0, 0, inf}};
}

double OptimalMethod::bytes_per_sample(const Request& req) const {
  // Two points per sample of w = 3 nq + nu unknowns; Ipopt holds the Jacobian, its KKT matrix
  // and MUMPS' factor of it. Measured (peak RSS less the process's 25 MB): 41 kB per sample for
  // the TEMSRAD link (w = 13), 52 kB for the Spong arm (w = 14); this estimate is 2.7-3x that.
  const double w = 3.0 * req.model->nq() + req.model->nu();
  const double transcription = 2 * w * 8.0 * (40 * w + 60);
  // The spline variant holds, per sample, the sensitivities of q, v, a and the sensors to the
  // np coefficients (twice: the motion and its linearisation's origin) and NLopt's dense
  // Jacobian rows of the band and the sensor bounds (SLSQP copies them into its workspace: x3).
  const YAML::Node& o = req.method_options;  // const: operator[] creates nothing
  if (o && o.IsMap() && o["parametrisation"] &&
      o["parametrisation"].as<std::string>() == "spline") {
    const double nc = o["spline_coefficients"] ? o["spline_coefficients"].as<double>() : 40;
    const double np = req.model->nu() * (nc - 1);
    const double rows = 2.0 * static_cast<double>(req.output_index.size()) +
                        (o["sensor_bounds"] ? 2.0 * o["sensor_bounds"].size() : 0);
    const double sens = 2 * 8.0 * np * (3.0 * req.model->nq() + req.model->ny());
    return Method::bytes_per_sample(req) + sens + 3 * 8.0 * np * rows;
  }
  return Method::bytes_per_sample(req) + transcription;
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
  // A saturated actuator cannot apply more than its limit: a bound (1e-7 inside, so that the
  // commands pass the saturation's check in invert()).
  for (double l : input_effects(req.model->effect_list(), *req.model).limit)
    s.saturation.push_back(std::isfinite(l) ? l * (1 - 1e-7) : l);
  s.effort_weight = opt.number("effort_weight");
  s.rate_weight = opt.number("rate_weight");
  s.smoothing = smoothing_of(req, opt.number("smoothing"));
  for (size_t i = 0; i < s.smoothing.size(); ++i)
    grid.summary().extra["smoothing_weight_" + req.model->inputs()[i]] = s.smoothing[i];
  s.vibration_weight = opt.number("vibration_weight");
  s.input_rate_bound = opt.number("input_rate_bound");
  s.exact_hessian = opt.flag("exact_hessian");
  if (s.input_rate_bound == 0)
    throw InputError(req.origin +
                     ": optimal.input_rate_bound = 0: must be > 0 (a rate of 0 would "
                     "hold every input at its rest value)");
  for (const NamedBound& b : opt.bounds("sensor_bounds"))
    s.sensor_bounds.push_back({b.index, b.lo, b.hi});
  if (opt.word("parametrisation") == "spline") {
    SplineSettings ss;
    ss.base = s;
    ss.coefficients = static_cast<int>(opt.integer("spline_coefficients"));
    ss.path_tolerance = opt.number("path_tolerance");
    ss.tol = 1e-2 * opt.number("tol");  // 1e-8 by default
    ss.max_evaluations = static_cast<int>(opt.integer("max_iterations"));
    if (!s.servo_whole_horizon) grid.set_path_window(0, req.path->duration());
    control.report(name().c_str(), 0);
    return solve_spline(req, ss, grid, control);
  }
  // `creq`: the request on the collocation grid (every `ratio`-th sample of the request's).
  const Request creq = collocation_request(req, opt.number("collocation_rate"));
  const int ratio = static_cast<int>(std::lround(req.sample_rate / creq.sample_rate));
  if (ratio > 1) grid.summary().extra["collocation_rate"] = creq.sample_rate;
  HermiteSimpson nlp(creq, s);
  // A unique inverse (no degree of freedom) meets the bounds or not: solved without them, and
  // refused naming the first one it breaks (Ipopt's interior point would search the empty set
  // at length before it says so).
  const bool unique = nlp.degrees_of_freedom() == 0;
  const bool bounded = nlp.has_inequalities();
  if (unique) nlp.relax_inequalities();
  if (!s.servo_whole_horizon) grid.set_path_window(0, req.path->duration());
  control.report(name().c_str(), 0);
  const Mat rigid = rigid_start(creq, nlp);
  std::string from = "rigid";
  const Mat warm = method_start(creq, nlp, s, control, &from);
  nlp.set_start(warm.size() ? warm : rigid);
  grid.summary().extra["start_from_" + from] = 1;
  NlpOptions o;
  // Optimality to tol, the constraints (equations of motion, the path) to 1e-8 or tighter: at
  // tol 1e-6 the TEMSRAD tip stops after its first Newton step, 5e-8 above the minimum energy
  // (which at 1e-8 it reaches in 5 iterations, 1.8x the time, and with near-impulses).
  o.tol = opt.number("tol");
  o.constraint_tol = std::min(o.tol, 1e-8);
  o.max_iterations = static_cast<int>(opt.integer("max_iterations"));
  o.log = control.log;
  int done_iterations = 0;
  o.iteration = [&](int iter, double, double) {
    control.check();
    control.report(name().c_str(), 0.9 * std::min(1.0, (done_iterations + iter) / 50.0));
    return true;
  };
  Summary& sum = grid.summary();
  const std::string bounds = bounds_text(req, s);
  if (bounded && !unique && s.servo_weight == 0) {
    // Hard servo constraint and bounds: first the nearest motion within the bounds (the servo
    // constraint soft, weight kPhaseOneWeight). Ipopt does not tell an empty feasible set from a
    // slow one (500 iterations on the TEMSRAD tip with |tau| <= 0.05, ~80 s); this problem is
    // always feasible, and its path error says whether the hard one is. The hard solve starts
    // from the rigid inverse all the same: from this solution, on its bounds, Ipopt took 10x
    // the iterations.
    TranscriptionSettings s1 = s;
    s1.servo_weight = kPhaseOneWeight;
    HermiteSimpson near(creq, s1);
    near.set_start(rigid);
    const NlpResult r1 = solve_nlp(near, o);
    done_iterations = r1.iterations;
    sum.extra["phase_one_iterations"] = r1.iterations;
    if (r1.status == NlpResult::Status::converged || r1.status == NlpResult::Status::acceptable) {
      double t_worst = 0;
      const double e = window_path_error(creq, near, r1.x, &t_worst);
      sum.extra["phase_one_path_error"] = e;
      // Refused only if the nearest motion is held back by a bound (a stiff model's soft optimum
      // may stray from the path by more for its energy alone: then the hard solve decides).
      if (e > kPhaseOneTolerance * path_scale(req) &&
          !first_broken_bound(creq, shrunk(s), near, r1.x).empty())
        throw InfeasibleError(req.origin +
                              ": method optimal: no motion meets the servo constraint "
                              "together with " +
                              bounds +
                              ": the nearest within them leaves the "
                              "path by " +
                              num_text(e) + " at " + time_text(t_worst) +
                              " (a soft servo constraint, optimal.servo_weight, tracks it that "
                              "way; or relax the bounds)");
    }
  }
  const NlpResult r = solve_nlp(nlp, o);
  sum.extra["ipopt_iterations"] = r.iterations + done_iterations;
  sum.extra["objective"] = r.objective;
  sum.extra["constraint_violation"] = r.constraint_violation;
  sum.extra["points"] = nlp.points();
  using St = NlpResult::Status;
  if (r.status == St::infeasible) {
    std::string why = std::string(s.servo_weight > 0 ? "" : "the servo constraint, ") +
                      "the rest at the ends" + (s.hold_ends ? " on the path's ends" : "");
    if (bounded && !unique) why += " and " + bounds;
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
  if (unique && bounded) {
    const std::string broken = first_broken_bound(creq, s, nlp, x);
    if (!broken.empty())
      throw InfeasibleError(req.origin + ": method optimal: " + bounds +
                            " cannot all hold: the servo constraint over the whole horizon "
                            "determines the motion, and " +
                            broken + " (relax the bound, or hold the path on its window only)");
  }
  auto point = [&](int p, int off, int len) -> Vec { return x.segment(nlp.at(p) + off, len); };
  Mat Yd;
  const double H = 1.0 / creq.sample_rate;
  // The quadratic through node j, the midpoint and node j+1 at θ ∈ [0, 1] of the `len` values
  // at offset `off` of each point's block: a and u between nodes as the collocation has them.
  auto quadratic = [&](int j, double th, int off, int len, double* out) {
    const double l[3] = {2 * (th - 0.5) * (th - 1), -4 * th * (th - 1), 2 * th * (th - 0.5)};
    for (int i = 0; i < len; ++i) {
      out[i] = 0;
      for (int r = 0; r < 3; ++r) out[i] += l[r] * x[nlp.at(2 * j + r) + off + i];
    }
  };
  grid.run(control, [&](Eigen::Index k, double t) {
    const int j = static_cast<int>(k / ratio), rem = static_cast<int>(k % ratio);
    Vec q, v, a, u;
    if (rem == 0) {  // a node
      const int p = 2 * j;
      q = point(p, 0, n), v = point(p, n, n), a = point(p, 2 * n, n), u = point(p, 3 * n, m);
    } else {
      // Between nodes, as the collocation has it: q and v cubic Hermite (from q, v and v, a at
      // the nodes), a and u quadratic through the node, the midpoint and the next node.
      const double th = static_cast<double>(rem) / ratio;
      const double h00 = (2 * th - 3) * th * th + 1, h10 = ((th - 2) * th + 1) * th,
                   h01 = (3 - 2 * th) * th * th, h11 = (th - 1) * th * th;
      const int p0 = 2 * j, p1 = p0 + 2;
      q = h00 * point(p0, 0, n) + h10 * H * point(p0, n, n) + h01 * point(p1, 0, n) +
          h11 * H * point(p1, n, n);
      v = h00 * point(p0, n, n) + h10 * H * point(p0, 2 * n, n) + h01 * point(p1, n, n) +
          h11 * H * point(p1, 2 * n, n);
      a.resize(n), u.resize(m);
      quadratic(j, th, 2 * n, n, a.data());
      quadratic(j, th, 3 * n, m, u.data());
    }
    req.path->eval(t, 0, Yd);
    grid.record(k, t, q, v, a, u, M.residual(t, q, v, a, u).cwiseAbs().maxCoeff(), Yd);
  });
  // The input between samples as the collocation has it (the replay plays it).
  const double t0 = req.t_start();
  const int intervals = (nlp.points() - 1) / 2;
  ReplayInput replay;
  replay.model = &M;
  replay.input = [&, t0, H, intervals, n](double t, double* out) {
    const int k = std::clamp(static_cast<int>(std::floor((t - t0) / H)), 0, intervals - 1);
    quadratic(k, std::clamp((t - (t0 + k * H)) / H, 0.0, 1.0), 3 * n, m, out);
  };
  replay.q0 = point(0, 0, n);
  replay.v0 = point(0, n, n);
  // The least elastic energy alone is indifferent to near-impulses in the input (they cost ~1e-7
  // of it, and grow with the sample rate): said where they dwarf the rigid inverse's input.
  const double rigid_peak = rigid.rightCols(m).cwiseAbs().maxCoeff();
  double peak = 0;
  for (int p = 0; p < nlp.points(); ++p)
    peak = std::max(peak, point(p, 3 * n, m).cwiseAbs().maxCoeff());
  if (rigid_peak > 0 && peak > 10 * rigid_peak && !s.has_rate() && !unique)
    sum.message += std::string(sum.message.empty() ? "" : "; ") + "the input peaks at " +
                   num_text(peak) + ", " + num_text(std::round(peak / rigid_peak)) +
                   "x the rigid inverse's: near-impulses of the least elastic energy (the "
                   "default optimal.smoothing, or a small optimal.rate_weight, smooths them: "
                   "docs/requests.md)";
  return grid.finish(control, replay);
}

}  // namespace flexinv
