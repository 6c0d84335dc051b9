// method: optimal (solvers/inversion/method_optimal.hpp, transcription.hpp), checked against the
// other methods and physics: with the servo constraint over the whole horizon a minimum-phase
// inverse is unique and must be dae's; with it on the path window only the elastic energy must
// not exceed stable inversion's; the transcription's derivatives against Ipopt's checker.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "problems/model_io.hpp"
#include "problems/text.hpp"
#include "solvers/inversion/compare.hpp"
#include "solvers/inversion/optimal_spline.hpp"
#include "solvers/inversion/transcription.hpp"
#include "solvers/numerics/bspline.hpp"
#include "test_support.hpp"

namespace flexinv {
namespace {

/// The bare least energy (smoothing: 0) is ill posed outside the path window: which of its
/// near-equal inputs Ipopt returns is the KKT solves' rounding (near-impulses of 0.2 to 1e5 N m
/// whose replay often fails). Its objective and peaks are still results: solved without the
/// replay's verdict.
InversionResult bare(const std::string& yaml) {
  InversionResult r = invert(test::request_text(yaml));
  EXPECT_EQ(r.summary.extra.count("objective"), 1u) << r.summary.message;  // Ipopt converged
  EXPECT_GT(r.trajectory.samples(), 0) << r.summary.message;
  return r;
}

InversionResult solved(const std::string& yaml) {
  InversionResult r = invert(test::request_text(yaml));
  EXPECT_TRUE(r.summary.usable()) << r.summary.message;
  return r;
}

double relative_l2(const Mat& a, const Mat& b) { return (a - b).norm() / b.norm(); }

/// (1/T_h) ∫ ½ qᵀ K_e q dt by Simpson's rule on the samples (an odd count): the objective of
/// optimal, for any method's trajectory.
double elastic_objective(const Trajectory& tr, const Mat& K) {
  const Eigen::Index N = tr.samples();
  EXPECT_EQ(N % 2, 1);
  const double h = tr.t[1] - tr.t[0];
  double J = 0;
  for (Eigen::Index k = 0; k < N; ++k) {
    const double w = (k == 0 || k == N - 1) ? 1 : (k % 2 ? 4 : 2);
    const Vec q = tr.q.row(k).transpose();
    J += w * h / 3 * 0.5 * q.dot(K * q);
  }
  return J / (tr.t[N - 1] - tr.t[0]);
}

/// (1/T_h) Σ_i W_i ∫ u̇_i² dt by differences of the samples: the smoothing's term of optimal's
/// objective (weights from its summary, `smoothing_weight_<input>`) for any method's trajectory.
double rate_cost(const Trajectory& tr, const InversionResult& opt, const Model& M) {
  double J = 0;
  for (int i = 0; i < M.nu(); ++i) {
    const auto w = opt.summary.extra.find("smoothing_weight_" + M.inputs()[i]);
    if (w == opt.summary.extra.end()) continue;
    for (Eigen::Index k = 0; k + 1 < tr.samples(); ++k) {
      const double h = tr.t[k + 1] - tr.t[k], r = (tr.u(k + 1, i) - tr.u(k, i)) / h;
      J += w->second * r * r * h;
    }
  }
  return J / (tr.t[tr.samples() - 1] - tr.t[0]);
}

const char* kHub = R"(
model: ../models/temsrad_arm.yaml
output: theta_hub
path: {type: rest_to_rest, start: [0.0], end: [0.5], duration: 1.0, order: 9}
post_actuation: 0.5
sample_rate: 1000
)";

TEST(Optimal, WithTheServoConstraintOnTheWholeHorizonAMinimumPhaseInverseIsDaes) {
  // TEMSRAD hub angle (relative degree 2) and the Spong arm's tip (elastic joints, degree 4):
  // the solution is unique from rest, so optimal must be the dae inverse.
  const std::string spong = R"(
model: ../models/spong_2link.yaml
output: [x_tip, y_tip]
path: {type: rest_to_rest, start: [1.5, 0.2], end: [1.0, 0.8], duration: 2.0, order: 9}
post_actuation: 0.5
sample_rate: 1000
)";
  for (const std::string& base : {std::string(kHub), spong}) {
    const InversionResult dae = solved(base + "method: dae\n");
    const InversionResult opt = solved(
        base + "method: optimal\noptimal: {servo_whole_horizon: true, rest_at_end: false}\n");
    EXPECT_LE(relative_l2(opt.trajectory.u, dae.trajectory.u), 1e-6);
    EXPECT_LE(relative_l2(opt.trajectory.q, dae.trajectory.q), 1e-6);
    EXPECT_LE(opt.summary.path_error_max, 1e-8);
    ASSERT_GE(opt.summary.replay_error_max, 0);
    // The replay runs on the input between samples as the collocation has it (quadratic).
    EXPECT_LE(opt.summary.replay_error_max, 1e-4);
    // The nonlinear arm starts from dae's inverse (at twice the rate: its samples are the
    // points), the QP from the rigid one (one step from anywhere).
    EXPECT_EQ(opt.summary.extra.count(base == kHub ? "start_from_rigid" : "start_from_dae"), 1u);
  }
}

/// A tip request on a TEMSRAD-like link file, 0.5 rad in 1 s with 0.5 s either side.
std::string window_request(const std::string& model, const std::string& output, int rate) {
  return "model: ../models/" + model + "\noutput: " + output +
         "\npath: {type: rest_to_rest, start: [0.0], end: [0.5], duration: 1.0, order: 9}\n"
         "pre_actuation: 0.5\npost_actuation: 0.5\nsample_rate: " +
         std::to_string(rate) + "\n";
}

/// optimal (with `options`, YAML flow map or "") beside another method on the same request: both
/// solved, and the other's trajectory in optimal's objective: its elastic energy, and that plus
/// the smoothing's rate term (J_other_total).
struct Beside {
  InversionResult other, opt;
  Mat K;
  double J_other = 0, J_other_total = 0, J_opt = 0;
};
Beside beside(const std::string& base, const std::string& other, const std::string& options) {
  Beside b;
  b.other = solved(base + "method: " + other + "\n");
  const std::string mine =
      base + "method: optimal\n" + (options.empty() ? "" : "optimal: " + options + "\n");
  b.opt = options.find("smoothing: 0") != std::string::npos ? bare(mine) : solved(mine);
  const Request req = test::request_text(mine);
  b.K = HermiteSimpson(req, {}).elastic_stiffness();
  b.J_other = elastic_objective(b.other.trajectory, b.K);
  b.J_other_total = b.J_other + rate_cost(b.other.trajectory, b.opt, *req.model);
  b.J_opt = b.opt.summary.extra.at("objective");
  return b;
}

TEST(Optimal, OnThePathWindowItNeedsNoMoreElasticEnergyThanStableInversion) {
  // The TEMSRAD tip (non-minimum phase). bvp's solution meets the servo constraint on the
  // window and is at rest at both ends up to its exponentially small truncation: it is
  // feasible for optimal, whose objective (elastic energy and the smoothing's rate term) can
  // only be lower, and so is the bare least energy's (smoothing: 0). The smoothing costs the
  // elastic energy 2e-4 of itself here.
  const std::string base = window_request("temsrad_arm.yaml", "theta_tip", 1000);
  const Beside b = beside(base, "bvp", "{tol: 1e-10}");
  const InversionResult& opt = b.opt;
  const double J_bvp = b.J_other_total, J_opt = b.J_opt;
  const double J_elastic = elastic_objective(opt.trajectory, b.K);
  EXPECT_NEAR(
      J_elastic + rate_cost(opt.trajectory, opt, *test::request_text(base + "method: bvp\n").model),
      J_opt, 1e-6 * J_opt);
  EXPECT_LE(J_opt, J_bvp * (1 + 1e-6)) << "bvp " << J_bvp << " optimal " << J_opt;
  EXPECT_GT(J_opt, 0.5 * J_bvp);  // the same order: both are the physical optimum's neighbours
  EXPECT_LE(J_elastic, b.J_other * (1 + 1e-3));
  const Beside b0 = beside(base, "bvp", "{tol: 1e-10, smoothing: 0}");
  EXPECT_LE(b0.J_opt, b0.J_other * (1 + 1e-6));
  EXPECT_EQ(b0.J_other_total, b0.J_other);  // no smoothing weight reported
  // The path holds on the window, the replay follows it, and the arm rests at both ends.
  EXPECT_LE(opt.summary.path_error_max, 1e-9);
  // 1e-7 .. 3e-6 rad (of 0.5) depending on how far Ipopt converges: the replay interpolates the
  // input quadratically between the points, which the optimum's fine structure feels.
  EXPECT_LE(opt.summary.replay_error_max, 1e-5);
  EXPECT_LE(opt.summary.extra.at("replay_deviation_outside_window"), 1e-5);
  const Trajectory& tr = opt.trajectory;
  EXPECT_LE(tr.v.row(0).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LE(tr.v.row(tr.samples() - 1).cwiseAbs().maxCoeff(), 1e-12);
  // Before the window the output is free: the tip moves ahead of the path (pre-actuation).
  const int tip = test::request_text(window_request("temsrad_arm.yaml", "theta_tip", 1000) +
                                     "method: optimal\n")
                      .output_index[0];
  EXPECT_GT(tr.y.col(tip).head(400).cwiseAbs().maxCoeff(), 1e-6);
}

TEST(Optimal, OnAMinimumPhaseWindowItNeedsNoMoreEnergyThanDae) {
  // The TEMSRAD hub (minimum phase) on its window with rest at the end: dae's inverse holds the
  // path from rest and rings out to rest by the horizon's end (up to its damped internal
  // dynamics), so it is feasible up to that and optimal's objective can only be lower. With the
  // elastic energy alone (smoothing: 0) the free output after the window lets the input grow
  // near-impulses of 1e5 N m whose replay fails, which the summary names; the default smoothing
  // makes it well posed (the comparison is then with dae's energy plus dae's smoothing term).
  const std::string base = R"(
model: ../models/temsrad_arm.yaml
output: theta_hub
path: {type: rest_to_rest, start: [0.0], end: [0.5], duration: 1.0, order: 9}
post_actuation: 1.0
sample_rate: 500
)";
  const InversionResult b0 = bare(base + "method: optimal\noptimal: {smoothing: 0}\n");
  test::expect_contains(b0.summary.message, {"near-impulses", "smoothing", "rate_weight"});
  const Beside b = beside(base, "dae", "");
  const InversionResult& opt = b.opt;
  const std::string mine = base + "method: optimal\n";
  EXPECT_EQ(opt.summary.message.find("near-impulses"), std::string::npos);
  const double J_dae = b.J_other_total, J_opt = b.J_opt;
  EXPECT_LE(J_opt, J_dae * (1 + 1e-6)) << "dae " << J_dae << " optimal " << J_opt;
  EXPECT_GT(J_opt, 0.1 * J_dae);
  EXPECT_LE(opt.summary.path_error_max, 1e-9);
  EXPECT_LE(opt.summary.replay_error_max, 1e-8);
  // compare runs it beside the others, with the request's own options (the methods compared
  // before it once wiped them: yaml-cpp nodes are shared references).
  CompareOptions co;
  co.methods = {"rigid", "dae", "optimal"};
  const Comparison c = compare(test::request_text(mine), co);
  ASSERT_EQ(c.methods.size(), 3u);
  for (const MethodComparison& m : c.methods) EXPECT_TRUE(m.ok) << m.method << ": " << m.message;
  EXPECT_EQ(c.methods[2].method, "optimal");
  EXPECT_NEAR(c.methods[2].peak_input[0], opt.summary.peak_inputs[0],
              1e-9 * opt.summary.peak_inputs[0]);
  EXPECT_LT(c.methods[1].track_max, 1e-6);  // dae's input played into the model
}

TEST(Optimal, OnTheOsuLinksWindowItNeedsNoMoreElasticEnergyThanStableInversion) {
  // Seed 003's OSU link (1/16 in aluminium, very flexible): the same comparison. Its bare
  // least-energy input (smoothing: 0) has near-impulses (3e3 N m where bvp's peaks at 0.6 N m):
  // the summary says so. With the default smoothing the input is smooth, of bvp's order, and the
  // replay stays on the path.
  const std::string base = window_request("osu_arm.yaml", "theta_tip", 500);
  const Beside b0 = beside(base, "bvp", "{smoothing: 0}");
  EXPECT_LE(b0.J_opt, b0.J_other * (1 + 1e-6)) << "bvp " << b0.J_other << " optimal " << b0.J_opt;
  test::expect_contains(b0.opt.summary.message, {"near-impulses", "smoothing"});
  const Beside b = beside(base, "bvp", "");
  const InversionResult &bvp = b.other, &opt = b.opt;
  const double J_bvp = b.J_other_total, J_opt = b.J_opt;
  EXPECT_LE(J_opt, J_bvp * (1 + 1e-6)) << "bvp " << J_bvp << " optimal " << J_opt;
  EXPECT_GT(J_opt, 0.5 * J_bvp);
  EXPECT_LE(opt.summary.path_error_max, 1e-9);
  EXPECT_LT(opt.summary.peak_inputs[0], 5 * bvp.summary.peak_inputs[0]);
  EXPECT_LE(opt.summary.replay_error_max, 1e-6);
  EXPECT_EQ(opt.summary.message.find("near-impulses"), std::string::npos);
}

TEST(Optimal, InvertsTheNonlinearFlexibleTwoLinkTipOnItsWindow) {
  // The flexible 2-link arm's tip (non-minimum phase, nonlinear: Ipopt's limited-memory
  // Hessian): the path holds on the window, the replay follows, and the elastic energy is not
  // above bvp's on the same horizon. Without pre- and post-actuation there is no solution from
  // rest to rest, and the refusal says what to give.
  const std::string base = R"(
model: ../models/flexible_2link.yaml
output: [x_tip, y_tip]
path: {type: rest_to_rest, start: [0.6, 0.25], end: [0.61, 0.26], duration: 1.0, order: 9}
sample_rate: 500
)";
  const std::string horizon = "pre_actuation: 0.3\npost_actuation: 0.3\n";
  const InversionResult bvp = solved(base + horizon + "method: bvp\n");
  const InversionResult opt = solved(base + horizon + "method: optimal\n");
  EXPECT_LE(opt.summary.path_error_max, 1e-9);
  EXPECT_LE(opt.summary.replay_error_max, 1e-8);
  // From bvp's inverse (feasible for the window problem): one or two iterations, where the
  // rigid start took three.
  EXPECT_EQ(opt.summary.extra.count("start_from_bvp"), 1u);
  EXPECT_LE(opt.summary.extra.at("ipopt_iterations"), 2);
  // A motion five times larger (0.14 m), where bvp's continuation fails (singular collocation
  // Jacobian at 77 % of it, after 7 s): its start is given up within its 2 s budget, and optimal
  // solves from the rigid one, path and replay held.
  std::string large = base;
  large.replace(large.find("end: [0.61, 0.26]"), 17, "end: [0.74, 0.25]");
  const InversionResult big = solved(large + horizon + "method: optimal\n");
  EXPECT_EQ(big.summary.extra.count("start_from_rigid"), 1u);
  EXPECT_LE(big.summary.path_error_max, 1e-9);
  EXPECT_LE(big.summary.replay_error_max, 1e-8);
  const Request req = test::request_text(base + horizon + "method: optimal\n");
  const Mat K = HermiteSimpson(req, {}).elastic_stiffness();
  // With the limited-memory Hessian Ipopt stops within 1e-4 of the minimum (here 2e-5 above
  // bvp's objective, at its tolerance); both in the same quadrature (Simpson on the samples).
  auto J = [&](const InversionResult& r) {
    return elastic_objective(r.trajectory, K) + rate_cost(r.trajectory, opt, *req.model);
  };
  EXPECT_LE(J(opt), J(bvp) * (1 + 1e-4)) << "bvp " << J(bvp) << " optimal " << J(opt);
  test::expect_contains(
      test::inversion_error<InfeasibleError>(test::request_text(base + "method: optimal\n")),
      {"method optimal", "no pre_actuation or no post_actuation"});
}

TEST(Optimal, AnInputBoundBelowAUniqueInversesPeakIsInfeasibleAndNamed) {
  // Over the whole horizon the minimum-phase inverse is unique (dae's): below its peak no input
  // exists, and the refusal names the bound, the input and when it is exceeded.
  const InversionResult dae = solved(std::string(kHub) + "method: dae\n");
  const double peak = dae.summary.peak_inputs[0];
  const std::string opt = std::string(kHub) +
                          "method: optimal\noptimal: {servo_whole_horizon: true, rest_at_end: "
                          "false, input_bound: ";
  const std::string msg = test::inversion_error<InfeasibleError>(
      test::request_text(opt + num_text(0.9 * peak) + "}\n"));
  test::expect_contains(msg,
                        {"method optimal", "input_bound = " + num_text(0.9 * peak), "tau reaches"});
  // Above it the bound is inactive: the same inverse.
  const InversionResult above = solved(opt + num_text(1.01 * peak) + "}\n");
  EXPECT_LE(relative_l2(above.trajectory.u, dae.trajectory.u), 1e-6);
}

// The TEMSRAD tip on its window at 500 Hz: the requests of the bound tests.
const char* kTip = R"(
model: ../models/temsrad_arm.yaml
method: optimal
output: theta_tip
path: {type: rest_to_rest, start: [0.0], end: [0.5], duration: 1.0, order: 9}
pre_actuation: 0.5
post_actuation: 0.5
sample_rate: 500
)";

double column_peak(const Trajectory& tr, const std::string& column) {
  const auto names = tr.columns();
  const auto it = std::find(names.begin(), names.end(), column);
  EXPECT_NE(it, names.end()) << column;
  if (it == names.end()) return 0;
  return tr.table().col(it - names.begin()).cwiseAbs().maxCoeff();
}

TEST(Optimal, AnInputBoundHoldsAndBelowWhatThePathNeedsAHardServoIsInfeasible) {
  // Without a bound the bare least-energy input (smoothing: 0) has near-impulses around the
  // window (0.2 to 200 N m, depending on the KKT solves' rounding); |tau| <= 0.15 still allows
  // the path on its window: the bound holds to 1e-9 and the path is met. (Any smoothing's input
  // peaks at 0.1148 N m, what the path needs on the window: 0.112 is refused.) |tau|
  // <= 0.05 does not: the hard servo constraint is refused naming the bound and how far the nearest
  // motion within it leaves the path; a soft one returns that motion, its path error reported, the
  // bound holding.
  const InversionResult free = bare(std::string(kTip) + "optimal: {tol: 1.0e-8, smoothing: 0}\n");
  ASSERT_GT(free.summary.peak_inputs[0], 0.2);
  const InversionResult feasible =
      solved(std::string(kTip) + "optimal: {input_bound: 0.15, smoothing: 0}\n");
  EXPECT_LE(feasible.summary.peak_inputs[0], 0.15 + 1e-9);
  EXPECT_LE(feasible.summary.path_error_max, 1e-8);
  EXPECT_GE(feasible.summary.extra.at("objective"),
            free.summary.extra.at("objective") * (1 - 1e-6));
  const std::string msg = test::inversion_error<InfeasibleError>(
      test::request_text(std::string(kTip) + "optimal: {input_bound: 0.05}\n"));
  test::expect_contains(msg, {"method optimal", "servo constraint", "input_bound = 0.05",
                              "leaves the path by", "servo_weight"});
  const InversionResult soft =
      solved(std::string(kTip) + "optimal: {input_bound: 0.05, servo_weight: 10000}\n");
  const InversionResult soft_free = solved(std::string(kTip) + "optimal: {servo_weight: 10000}\n");
  EXPECT_LE(soft.summary.peak_inputs[0], 0.05 + 1e-9);
  EXPECT_GT(soft.summary.path_error_max, 1e-3);  // what the bound costs, reported
  EXPECT_LT(soft_free.summary.path_error_max, 1e-4);
  EXPECT_NEAR(soft.summary.replay_error_max, soft.summary.path_error_max,
              0.05 * soft.summary.path_error_max);
}

TEST(Optimal, AStrainBoundHoldsAndChangesTheSolution) {
  // The base strain peaks at 4.3e-4 on the path: bounded to 3e-4 (inputs within 0.5 N m, soft
  // servo constraint), it holds at every point and the path error grows from 6e-6 to ~1e-2 — the
  // tip cannot follow the path that fast with a link strained less. With the hard servo
  // constraint the bound is refused, named.
  const std::string base = std::string(kTip) + "optimal: {servo_weight: 10000, input_bound: 0.5";
  const InversionResult free = solved(base + "}\n");
  const InversionResult strained = solved(base + ", sensor_bounds: {eps_base: 3.0e-4}}\n");
  EXPECT_GT(column_peak(free.trajectory, "eps_base"), 4e-4);
  EXPECT_LE(column_peak(strained.trajectory, "eps_base"), 3e-4 * (1 + 1e-8));
  EXPECT_LE(strained.summary.peak_inputs[0], 0.5 + 1e-9);
  EXPECT_LT(free.summary.path_error_max, 1e-4);
  EXPECT_GT(strained.summary.path_error_max, 1e-3);
  test::expect_contains(
      test::inversion_error<InfeasibleError>(test::request_text(
          std::string(kTip) + "optimal: {sensor_bounds: {eps_base: [-3.0e-4, 3.0e-4]}}\n")),
      {"the bound on eps_base", "leaves the path by"});
}

TEST(Optimal, InputRateBoundsAndWeightsSmoothTheInput) {
  // The least elastic energy alone (smoothing: 0) has near-impulses (rates of 1e2-1e3 N m/s); an
  // input-rate bound holds (to the constraint tolerance, 1e-8 of it) with the path still met, and
  // the default smoothing's weight on ∫ u̇² gives a smooth input whose replay follows the path to
  // 1e-9; a rate weight on top smooths it further. A weight on the residual vibration after the
  // path lowers the tip's deviation from its end there.
  auto max_rate = [](const Trajectory& tr) {
    double r = 0;
    for (Eigen::Index k = 0; k + 1 < tr.samples(); ++k)
      r = std::max(r, std::abs(tr.u(k + 1, 0) - tr.u(k, 0)) / (tr.t[k + 1] - tr.t[k]));
    return r;
  };
  auto post_deviation = [](const Trajectory& tr, const std::string& col) {
    const auto names = tr.columns();
    const auto c = std::find(names.begin(), names.end(), col) - names.begin();
    double d = 0;
    for (Eigen::Index k = 0; k < tr.samples(); ++k)
      if (tr.t[k] > 1.0) d = std::max(d, std::abs(tr.table()(k, c) - 0.5));
    return d;
  };
  const InversionResult free = bare(std::string(kTip) + "optimal: {tol: 1.0e-8, smoothing: 0}\n");
  EXPECT_GT(max_rate(free.trajectory), 50);
  const InversionResult bounded =
      solved(std::string(kTip) + "optimal: {input_rate_bound: 20, smoothing: 0}\n");
  EXPECT_LE(max_rate(bounded.trajectory), 20 * (1 + 1e-8));
  EXPECT_LE(bounded.summary.path_error_max, 1e-8);
  const InversionResult smooth = solved(std::string(kTip) + "optimal: {}\n");
  EXPECT_LT(max_rate(smooth.trajectory), 5);
  EXPECT_LE(smooth.summary.replay_error_max, 1e-9);
  const InversionResult smoother = solved(std::string(kTip) + "optimal: {rate_weight: 1e-5}\n");
  EXPECT_LT(max_rate(smoother.trajectory), max_rate(smooth.trajectory));
  const InversionResult still = solved(std::string(kTip) + "optimal: {vibration_weight: 100}\n");
  EXPECT_LT(post_deviation(still.trajectory, "theta_tip"),
            0.5 * post_deviation(smooth.trajectory, "theta_tip"));
}

TEST(Optimal, ACoarserCollocationGridGivesTheSameInverseAtFourthOrder) {
  // The TEMSRAD tip at 1 kHz collocated at 500 and 250 Hz (collocation_rate), the samples between
  // nodes from the collocation's interpolation: the inputs approach the 1 kHz grid's at fourth
  // order (x16 per halving; 8 asked), the path and the replay hold to 1e-8, the energy to 1e-8.
  const std::string base =
      window_request("temsrad_arm.yaml", "theta_tip", 1000) + "method: optimal\n";
  const InversionResult fine = solved(base);
  std::vector<double> err;
  for (const char* rate : {"500", "250"}) {
    const InversionResult c = solved(base + "optimal: {collocation_rate: " + rate + "}\n");
    ASSERT_EQ(c.trajectory.samples(), fine.trajectory.samples());
    EXPECT_EQ(c.summary.extra.at("collocation_rate"), std::stod(rate));
    EXPECT_LE(c.summary.path_error_max, 1e-8) << rate;
    EXPECT_LE(c.summary.replay_error_max, 1e-8) << rate;
    EXPECT_NEAR(c.summary.extra.at("objective"), fine.summary.extra.at("objective"),
                1e-8 * fine.summary.extra.at("objective"));
    err.push_back(relative_l2(c.trajectory.u, fine.trajectory.u));
  }
  EXPECT_LE(err[1], 1e-4);
  EXPECT_GE(err[1] / err[0], 8) << err[0] << " " << err[1];
  // A rate that does not divide the sample rate, or whose nodes miss the window, is named.
  test::expect_contains(test::inversion_error<InputError>(
                            test::request_text(base + "optimal: {collocation_rate: 300}\n")),
                        {"optimal.collocation_rate = 300", "must divide the sample_rate"});
  std::string late = base;
  late.replace(late.find("pre_actuation: 0.5"), 18, "pre_actuation: 0.503");
  test::expect_contains(test::inversion_error<InputError>(
                            test::request_text(late + "optimal: {collocation_rate: 250}\n")),
                        {"optimal.collocation_rate = 250", "multiples of 1/collocation_rate"});
}

TEST(Optimal, TheSmoothingWeightIsTheCompliantModesClosedForm) {
  // Two masses m1 (driven by F) and m2 joined by a spring k: F accelerates both, a = F/(m1+m2),
  // and the spring carries m2 a, so a slow F holds the elastic energy ½ C F² with C = m2² / (k
  // (m1+m2)²); the one elastic mode has ω² = k (m1+m2) / (m1 m2). The smoothing's weight is
  // s C / (2 ω²) = s m1 m2³ / (2 k² (m1+m2)³), at any rest position and input.
  const auto M = load_model_text(
      "name: two\ntype: spring_chain\nmasses: [2.0, 3.0]\nsprings: [50.0]\ninputs: [F]\n",
      "two.yaml");
  const Mat K = elastic_stiffness_of(*M, "two.yaml");
  const double m1 = 2, m2 = 3, k = 50;
  const double W = m1 * m2 * m2 * m2 / (2 * k * k * std::pow(m1 + m2, 3));
  for (double s : {1.0, 4.0}) {
    const std::vector<double> w =
        smoothing_weights(*M, K, 0.3, Vec::Constant(2, 0.7), Vec::Zero(1), s);
    ASSERT_EQ(w.size(), 1u);
    EXPECT_NEAR(w[0], s * W, 1e-12 * W);
  }
  EXPECT_TRUE(smoothing_weights(*M, K, 0, Vec::Zero(2), Vec::Zero(1), 0).empty());
  // A single mass has no elastic mode: nothing to smooth against.
  const auto one =
      load_model_text("name: one\ntype: spring_chain\nmasses: [2.0]\ninputs: [F]\n", "one.yaml");
  EXPECT_TRUE(smoothing_weights(*one, elastic_stiffness_of(*one, "one.yaml"), 0, Vec::Zero(1),
                                Vec::Zero(1), 1)
                  .empty());
}

TEST(Optimal, HermiteSimpsonConvergesAtFourthOrder) {
  // The unique whole-horizon inverse of the TEMSRAD hub against dae's (exact at the samples to
  // IDAS's 1e-12): the input's error falls by 2^4 per halving of the step.
  std::vector<double> err;
  for (const char* rate : {"50", "100", "200"}) {
    std::string base = kHub;
    base.replace(base.find("sample_rate: 1000"), 17, std::string("sample_rate: ") + rate);
    const InversionResult dae = solved(base + "method: dae\ndae: {rtol: 1e-12, atol: 1e-14}\n");
    const InversionResult opt =
        solved(base +
               "method: optimal\noptimal: {servo_whole_horizon: true, rest_at_end: false, "
               "tol: 1e-12}\n");
    err.push_back((opt.trajectory.u - dae.trajectory.u).cwiseAbs().maxCoeff());
  }
  for (size_t i = 1; i < err.size(); ++i) {
    const double order = std::log2(err[i - 1] / err[i]);
    EXPECT_GT(order, 3.5) << "errors " << err[i - 1] << " -> " << err[i];
    EXPECT_LT(order, 4.5) << "errors " << err[i - 1] << " -> " << err[i];
  }
}

/// The request with the TEMSRAD model replaced by a copy that has one effect (YAML flow map).
std::string with_effect(std::string request, const std::string& effect, const std::string& tag) {
  std::ifstream in(test::example("models/temsrad_arm.yaml"));
  std::stringstream model;
  model << in.rdbuf();
  std::string text = model.str();
  text.replace(text.find("effects: []"), 11, "effects:\n  - " + effect);
  const auto dir = std::filesystem::temp_directory_path() / "flexinv_optimal_effects";
  std::filesystem::create_directories(dir);
  const auto file = dir / (tag + ".yaml");
  std::ofstream(file) << text;
  request.replace(request.find("../models/temsrad_arm.yaml"), 26, file.string());
  return request;
}

TEST(Optimal, RefusesWhatItCannotInvertAndBadOptions) {
  const std::string base = std::string(kHub) + "method: optimal\n";
  // A stiffness that grows with the deflection makes the elastic energy non-quadratic, and
  // backlash leaves the motion without a unique input: both refused with the reason.
  test::expect_contains(
      test::error_of([&] {
        invert(test::request_text(with_effect(
            base, "{type: amplitude_dependent_stiffness, input: tau, kappa: 50}", "stiffening")));
      }),
      {"method optimal", "elastic energy", "quadratic"});
  test::expect_contains(
      test::error_of([&] {
        test::request_text(with_effect(
            base, "{type: backlash, input: tau, width: 0.01, J_motor: 1.0e-4}", "backlash"));
      }),
      {"method = optimal", "backlash", "one input per motion"});
  test::expect_contains(
      test::error_of([&] { test::request_text(base + "optimal: {servo: soft}\n"); }),
      {"servo", "optimal"});
  test::expect_contains(
      test::error_of([&] { test::request_text(base + "optimal: {input_bound: -1}\n"); }),
      {"input_bound", "-1"});
  test::expect_contains(test::error_of([&] {
                          test::request_text(base + "optimal: {sensor_bounds: {eps_top: 1e-4}}\n");
                        }),
                        {"sensor_bounds.eps_top", "unknown sensor", "eps_base"});
  test::expect_contains(
      test::error_of([&] {
        test::request_text(base + "optimal: {sensor_bounds: {eps_base: [2e-4, 1e-4]}}\n");
      }),
      {"eps_base", "lo < hi"});
  test::expect_contains(test::error_of([&] {
                          test::request_text(base + "optimal: {sensor_bounds: {eps_base: -1}}\n");
                        }),
                        {"eps_base", "-1"});
  test::expect_contains(
      test::error_of([&] { test::request_text(base + "optimal: {sensor_bounds: 3}\n"); }),
      {"sensor_bounds", "map from sensor names"});
  test::expect_contains(
      test::error_of([&] { test::request_text(base + "optimal: {sensor_bounds: {[1]: 2}}\n"); }),
      {"sensor_bounds", "keys must be sensor names"});
  test::expect_contains(test::inversion_error<InputError>(
                            test::request_text(base + "optimal: {input_rate_bound: 0}\n")),
                        {"optimal.input_rate_bound = 0", "must be > 0"});
}

/// Ipopt's derivative checker on the transcription of a short, coarse request for `model`'s
/// `outputs` (from its initial pose, by 0.01), at a start perturbed off the rest (so that the
/// second-order terms of the motion are exercised): the report it writes.
std::string derivative_report(const std::string& model_file, const std::vector<std::string>& out,
                              TranscriptionSettings settings = {},
                              const std::string& bounded = "") {
  auto model = load_model_file(test::example("models/" + model_file));
  if (!bounded.empty()) settings.sensor_bounds.push_back({model->sensor_index(bounded), -1, 2});
  settings.exact_hessian = true;
  const Vec y0 = model->outputs(model->initial_q(), Vec::Zero(model->nq()), Vec::Zero(model->nq()));
  std::string names, start, end;
  for (size_t i = 0; i < out.size(); ++i) {
    const double v = y0[model->sensor_index(out[i])];
    names += (i ? ", " : "") + out[i];
    start += (i ? ", " : "") + num_text(v, 17);
    end += (i ? ", " : "") + num_text(v + 0.01, 17);
  }
  // Ipopt's second-order checker's own work grows faster than quadratically with the variables
  // (at this horizon, 260-273 of them: 37 s for flexible_2link, 56 s for the Sawyer inside
  // CheckDerivatives; minutes at 0.16 s): a short horizon, a point before, five inside and one
  // after the path window.
  const Request req = test::request_text(
      "model: ../models/" + model_file + "\nmethod: optimal\noutput: [" + names +
      "]\npath: {type: rest_to_rest, start: [" + start + "], end: [" + end +
      "], duration: 0.04}\npre_actuation: 0.01\npost_actuation: 0.01\nsample_rate: 100\n");
  HermiteSimpson nlp(req, settings);
  Vec x;
  nlp.start(x);
  Mat rows(nlp.points(), nlp.block());
  for (int p = 0; p < nlp.points(); ++p)
    for (int c = 0; c < nlp.block(); ++c)
      rows(p, c) = x[nlp.at(p) + c] + 1e-3 * std::sin(1.0 + 0.7 * p + 1.3 * c);
  nlp.set_start(rows);
  NlpOptions o;
  o.derivative_test = "second-order";
  o.derivative_test_log =
      (std::filesystem::temp_directory_path() / ("flexinv_derivatives_" + model_file + ".txt"))
          .string();
  o.max_iterations = 0;
  solve_nlp(nlp, o);
  std::ifstream f(o.derivative_test_log);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

TEST(Optimal, ASoftServoConstraintTradesPathErrorForElasticEnergy) {
  // servo_weight w_y: the path error is reported (not zero), falls as w_y grows, and the elastic
  // energy it buys stays below the hard constraint's.
  const std::string base = kTip;
  const InversionResult hard = solved(base);
  const InversionResult loose = solved(base + "optimal: {servo_weight: 100}\n");
  const InversionResult tight = solved(base + "optimal: {servo_weight: 10000}\n");
  EXPECT_GT(loose.summary.path_error_max, tight.summary.path_error_max);
  EXPECT_GT(tight.summary.path_error_max, 1e-7);
  EXPECT_LT(tight.summary.path_error_max, 1e-4);
  const Request req = test::request_text(base);
  const Mat K = HermiteSimpson(req, {}).elastic_stiffness();
  EXPECT_LT(elastic_objective(loose.trajectory, K), elastic_objective(hard.trajectory, K));
}

TEST(Optimal, IpoptsDerivativeCheckerPassesOnEveryModelType) {
  // First and second order on a flexible link (linear), elastic-joint and flexible-link serial
  // arms (nonlinear: the exact Hessian of exact_hessian, with the servo rows at the
  // acceleration level), a spring chain.
  const std::vector<std::pair<std::string, std::vector<std::string>>> cases = {
      {"temsrad_arm.yaml", {"theta_tip"}},
      {"spong_2link.yaml", {"x_tip", "y_tip"}},
      {"flexible_2link.yaml", {"x_tip", "y_tip"}},
      {"chain3.yaml", {"p3"}}};
  // With every optional term and row: the soft servo, effort, input rate and residual vibration
  // in the objective, input-rate and sensor-bound rows (a strain; the Spong tip's x, nonlinear).
  TranscriptionSettings soft;
  soft.servo_weight = 10;
  soft.effort_weight = 0.1;
  soft.rate_weight = 0.01;
  soft.vibration_weight = 3;
  soft.input_rate_bound = 50;
  for (const auto& [file, outputs] : cases)
    for (const TranscriptionSettings& s : {TranscriptionSettings{}, soft}) {
      if (s.servo_weight > 0 && file != "temsrad_arm.yaml" && file != "spong_2link.yaml")
        continue;  // the soft terms on a QP (second order) and on a nonlinear arm suffice
      SCOPED_TRACE(file + (s.servo_weight > 0 ? " (soft servo, effort, rates, bounds)" : ""));
      const std::string bounded = s.servo_weight == 0          ? ""
                                  : file == "temsrad_arm.yaml" ? "eps_base"
                                                               : "x_tip";
      const std::string report = derivative_report(file, outputs, s, bounded);
      EXPECT_NE(report.find("Starting derivative checker"), std::string::npos)
          << report.substr(0, 2000);
      EXPECT_NE(report.find("No errors detected by derivative checker"), std::string::npos)
          << report.substr(0, 4000);
    }
}

// The spatial arm (#20): its Newton–Euler residual and hand sensors on the same checker, first
// and second order (the exact Hessian's per-point blocks from its Taylor jets).
TEST(Optimal, IpoptsDerivativeCheckerPassesOnTheSpatialArm) {
  const std::string report =
      derivative_report("sawyer_3dof_elastic.yaml", {"hand_x", "hand_y", "hand_z"});
  EXPECT_NE(report.find("Starting derivative checker"), std::string::npos)
      << report.substr(0, 2000);
  EXPECT_NE(report.find("No errors detected by derivative checker"), std::string::npos)
      << report.substr(0, 4000);
}

// The lambda robot (#19): its loop closed in the residual and the sensors, the servo rows on the
// copy of the model with the outputs as its only sensors, their Jacobian and Hessian from
// q-directions alone.
// Ipopt's checker takes minutes on it (and its beams' residual gradients of ~1e5 need a larger
// step than Ipopt's 1e-8 there), so the Hessian of the Lagrangian, σ ∇²f + Σ λ_k ∇²g_k, is checked
// directly against central differences of its exact gradient σ ∇f + Jᵀλ, and the Jacobian
// against those of the constraints, in every variable of three points: before the path window
// (equations of motion only), its first point (servo rows on y, ẏ, ÿ) and one inside it (ÿ).
TEST(Optimal, TheLambdaRobotsExactDerivativesAreCentralDifferences) {
  const Request req = test::request_text(
      "model: ../models/lambda_model1.yaml\nmethod: optimal\noutput: [ee_x, ee_y]\n"
      "path: {type: line, start: [0.5, 0.8660], end: [0.52, 0.856], max_speed: 0.5}\n"
      "pre_actuation: 0.02\npost_actuation: 0.02\nsample_rate: 100\n");
  TranscriptionSettings s;
  s.exact_hessian = true;
  HermiteSimpson nlp(req, s);
  Vec x;
  nlp.start(x);
  for (Eigen::Index i = 0; i < x.size(); ++i) x[i] += 1e-2 * std::sin(1.0 + 0.7 * i);
  Vec lambda(nlp.constraints());
  for (Eigen::Index k = 0; k < lambda.size(); ++k) lambda[k] = std::cos(0.3 + 1.1 * k);
  const double sigma = 0.7;
  std::vector<int> jr, jc, hr, hc;
  nlp.jacobian_structure(jr, jc);
  nlp.hessian_structure(hr, hc);
  auto lagrangian_gradient = [&](const Vec& at) {
    Vec g;
    nlp.gradient(at, g);
    std::vector<double> jv(jr.size());
    nlp.jacobian_values(at, jv.data());
    g *= sigma;
    for (size_t e = 0; e < jv.size(); ++e) g[jc[e]] += lambda[jr[e]] * jv[e];
    return g;
  };
  std::vector<double> hv(hr.size());
  nlp.hessian_values(x, sigma, lambda, hv.data());
  Mat H = Mat::Zero(x.size(), x.size());
  for (size_t e = 0; e < hv.size(); ++e) {
    H(hr[e], hc[e]) += hv[e];
    if (hr[e] != hc[e]) H(hc[e], hr[e]) += hv[e];
  }
  // The Jacobian itself against central differences of the constraints (the loop closure, the
  // servo rows' Jacobian seeded in q alone).
  std::vector<double> jv(jr.size());
  nlp.jacobian_values(x, jv.data());
  Mat Jd = Mat::Zero(nlp.constraints(), x.size());
  for (size_t e = 0; e < jv.size(); ++e) Jd(jr[e], jc[e]) += jv[e];
  // t = −0.015 s, 0 (the window's first point), 0.01 s
  int checked = 0;
  for (int p : {1, 4, 6}) {
    for (int c = 0; c < nlp.block(); ++c) {
      const int i = nlp.at(p) + c;
      const double h = 1e-5 * std::max(1.0, std::abs(x[i]));
      Vec xp = x, xm = x;
      xp[i] += h;
      xm[i] -= h;
      const Vec fd = (lagrangian_gradient(xp) - lagrangian_gradient(xm)) / (2 * h);
      const double scale = std::max(1.0, fd.cwiseAbs().maxCoeff());
      const double err = (fd - H.col(i)).cwiseAbs().maxCoeff() / scale;
      EXPECT_LT(err, 1e-6) << "point " << p << " variable " << c << ": column max " << scale;
      Vec gp, gm;
      nlp.constraint_values(xp, gp);
      nlp.constraint_values(xm, gm);
      const Vec gfd = (gp - gm) / (2 * h);
      const double gscale = std::max(1.0, gfd.cwiseAbs().maxCoeff());
      EXPECT_LT((gfd - Jd.col(i)).cwiseAbs().maxCoeff() / gscale, 1e-7)
          << "Jacobian, point " << p << " variable " << c;
      ++checked;
    }
  }
  EXPECT_EQ(checked, 3 * nlp.block());
}

TEST(Optimal, OnTheLambdaRobotsWindowItNeedsNoMoreElasticEnergyThanStableInversion) {
  // A third of seed 000's line (bvp inverts it): bvp's inverse holds the end-effector on the
  // window and is at rest at both ends up to its truncation, so it is nearly feasible for
  // optimal, whose least energy (on its 200 Hz collocation, the output at 1 kHz) is no higher
  // and of the same order; both replays track the line.
  const Request breq = load_request_file(test::example("requests/lambda_line_bvp.yaml"));
  std::stringstream file;
  file << std::ifstream(test::example("requests/lambda_line_bvp.yaml")).rdbuf();
  std::string text = file.str();
  text.replace(text.find("method: bvp"), 11, "method: optimal");
  text.replace(text.find("bvp: {tol: 0.01}"), 16,
               "optimal: {exact_hessian: true, collocation_rate: 200}");
  const InversionResult bvp = invert(breq);
  const InversionResult opt = solved(text);
  ASSERT_TRUE(bvp.summary.usable()) << bvp.summary.message;
  EXPECT_LE(bvp.summary.replay_error_max, 1e-5);
  EXPECT_LE(opt.summary.replay_error_max, 1e-5);
  EXPECT_LE(opt.summary.path_error_max, 1e-6);
  EXPECT_LE(opt.summary.extra.at("loop_closure_max"), 1e-10);
  const Mat K = HermiteSimpson(breq, {}).elastic_stiffness();
  auto J = [&](const InversionResult& r) {  // trapezoid on the 1 kHz samples (an even count)
    const Trajectory& tr = r.trajectory;
    double e = 0;
    for (Eigen::Index k = 0; k + 1 < tr.samples(); ++k) {
      const Vec a = tr.q.row(k).transpose(), b = tr.q.row(k + 1).transpose();
      e += 0.25 * (a.dot(K * a) + b.dot(K * b)) * (tr.t[k + 1] - tr.t[k]);
    }
    return e / (tr.t[tr.samples() - 1] - tr.t[0]) + rate_cost(tr, opt, *breq.model);
  };
  EXPECT_LE(J(opt), J(bvp) * (1 + 1e-3)) << "bvp " << J(bvp) << " optimal " << J(opt);
  EXPECT_GT(J(opt), 0.5 * J(bvp));
}

TEST(OptimalSpline, TheCubicBSplineIsAPartitionOfUnityWithItsDerivative) {
  const CubicBSpline sp(-0.5, 1.5, 12);
  Vec c(12);
  for (int j = 0; j < 12; ++j) c[j] = std::sin(0.7 * j) + 0.1 * j * j;
  for (double t = -0.5; t <= 1.5; t += 0.013) {
    const CubicBSpline::Local L = sp.at(t);
    double sum = 0, rate = 0;
    for (int r = 0; r < 4; ++r) sum += L.value[r], rate += L.rate[r];
    EXPECT_NEAR(sum, 1, 1e-14);
    EXPECT_NEAR(rate, 0, 1e-12);
    for (int r = 0; r < 4; ++r) EXPECT_GE(L.value[r], -1e-15);
    if (t > -0.49 && t < 1.49) {
      const double h = 1e-6;
      const double fd = (sp.value(c.data(), t + h) - sp.value(c.data(), t - h)) / (2 * h);
      EXPECT_NEAR(sp.rate(c.data(), t), fd, 1e-6 * std::max(1.0, std::abs(fd))) << t;
    }
  }
  EXPECT_NEAR(sp.value(c.data(), -0.5), c[0], 1e-15);
  EXPECT_NEAR(sp.value(c.data(), 1.5), c[11], 1e-14);
  EXPECT_NEAR(sp.value(c.data(), 3.0), c[11], 1e-14);  // held outside
  // The derivative's coefficients: s'(a) = d_0 (c_1 − c_0).
  EXPECT_NEAR(sp.rate(c.data(), -0.5), sp.rate_factor(0) * (c[1] - c[0]), 1e-10);
}

TEST(OptimalSpline, TracksTheTipWithinItsBandAtTheTranscriptionsEnergy) {
  // The TEMSRAD tip (non-minimum phase) with the input as 40 cubic B-splines: the path within
  // the band (1e-3 of its 0.5 rad) on the window, in the replay too, at rest at both ends, with
  // the transcription's elastic energy to within a few percent (lower: the band is a freedom the
  // exact path does not have) and a smooth input where the transcription's has near-impulses.
  // Both on the bare least energy (smoothing: 0), the objective the spline's smoothness is
  // compared on.
  const std::string spline = std::string(kTip) + "optimal: {parametrisation: spline, smoothing: 0";
  const InversionResult hs = bare(std::string(kTip) + "optimal: {tol: 1.0e-8, smoothing: 0}\n");
  const InversionResult sp = solved(spline + "}\n");
  const double band = 5e-4;
  EXPECT_LE(sp.summary.path_error_max, band * (1 + 1e-4));
  EXPECT_LE(sp.summary.replay_error_max, band * (1 + 1e-3));
  const Request req = test::request_text(kTip);
  const Mat K = HermiteSimpson(req, {}).elastic_stiffness();
  const double J = sp.summary.extra.at("objective");
  EXPECT_NEAR(elastic_objective(sp.trajectory, K), J, 1e-9 * J);  // the same quadrature
  const double J_hs = hs.summary.extra.at("objective");
  EXPECT_LE(J, J_hs);
  EXPECT_GE(J, 0.95 * J_hs);
  EXPECT_LT(sp.summary.peak_inputs[0], 0.2);
  EXPECT_GT(hs.summary.peak_inputs[0], 1.5 * sp.summary.peak_inputs[0]);
  const Trajectory& tr = sp.trajectory;
  const double v_peak = tr.v.col(0).cwiseAbs().maxCoeff();
  EXPECT_LE(tr.v.row(0).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LE(tr.v.row(tr.samples() - 1).cwiseAbs().maxCoeff(), 1e-3 * v_peak);
  // A band five times narrower holds too, and costs energy.
  const InversionResult narrow = solved(spline + ", path_tolerance: 1.0e-4}\n");
  EXPECT_LE(narrow.summary.path_error_max, 1e-4 * (1 + 1e-4));
  EXPECT_GT(narrow.summary.extra.at("objective"), J);
  EXPECT_LE(narrow.summary.extra.at("objective"), J_hs * (1 + 1e-6));
  // A soft servo constraint tracks more closely than the band and costs about the exact energy.
  const InversionResult soft = solved(spline + ", servo_weight: 10000}\n");
  EXPECT_LT(soft.summary.path_error_max, 5e-5);
}

TEST(OptimalSpline, ItsMotionFromOneLinearisationIsTheSimulatedOne) {
  // A linear model's motion is affine in the coefficients: SLSQP on the motion from one
  // simulation with sensitivities must find what it finds when every trial is simulated.
  // (With 20 coefficients, 11 rest and end rows and the band active at many samples, SLSQP on
  // the exact linear problem stopped 2 % above the minimum that the simulated trials' noise let
  // it reach: few coefficients for many constraints are fragile either way.)
  std::string text = std::string(kTip);
  text.replace(text.find("sample_rate: 500"), 16, "sample_rate: 200");
  const Request req = test::request_text(text);
  SplineSettings s;
  s.coefficients = 40;
  SolveControl control;
  auto run = [&](bool affine) {
    s.affine = affine;
    GridDriver grid(req, "optimal", GridDriver::Clock::now());
    grid.set_path_window(0, req.path->duration());
    return solve_spline(req, s, grid, control);
  };
  const InversionResult a = run(true), b = run(false);
  ASSERT_TRUE(a.summary.usable()) << a.summary.message;
  ASSERT_TRUE(b.summary.usable()) << b.summary.message;
  EXPECT_EQ(a.summary.extra.at("simulations"), 2);  // one with sensitivities, one to check
  EXPECT_GT(b.summary.extra.at("simulations"), 5);
  EXPECT_NEAR(a.summary.extra.at("objective"), b.summary.extra.at("objective"),
              1e-5 * b.summary.extra.at("objective"));
  EXPECT_LE(relative_l2(a.trajectory.u, b.trajectory.u), 1e-3);
}

TEST(OptimalSpline, BoundsHoldOnTheCoefficientsAndTheSamples) {
  // The free spline input peaks at 0.115 N m: |tau| <= 0.11 holds everywhere (a B-spline lies
  // in the convex hull of its coefficients) with the path in its band; an input-rate bound
  // holds likewise; a strain bound below the free peak holds on every sample (soft servo).
  const std::string spline = std::string(kTip) + "optimal: {parametrisation: spline";
  const InversionResult free = solved(spline + "}\n");
  ASSERT_GT(free.summary.peak_inputs[0], 0.112);
  const InversionResult bounded = solved(spline + ", input_bound: 0.11}\n");
  EXPECT_LE(bounded.summary.peak_inputs[0], 0.11 + 1e-12);
  EXPECT_LE(bounded.summary.path_error_max, 5e-4 * (1 + 1e-4));
  auto max_rate = [](const Trajectory& tr) {
    double r = 0;
    for (Eigen::Index k = 0; k + 1 < tr.samples(); ++k)
      r = std::max(r, std::abs(tr.u(k + 1, 0) - tr.u(k, 0)) / (tr.t[k + 1] - tr.t[k]));
    return r;
  };
  // The free input's rate peaks at 1.04 N m/s; bounding the derivative's coefficients is
  // conservative (at 0.8 of the peak the band cannot be held with 40 coefficients).
  ASSERT_GT(max_rate(free.trajectory), 1.02);
  const InversionResult rate = solved(spline + ", input_rate_bound: 1.0}\n");
  EXPECT_LE(max_rate(rate.trajectory), 1.0 * (1 + 1e-3));
  EXPECT_GT(rate.summary.extra.at("objective"), free.summary.extra.at("objective"));
  const double eps_free = column_peak(free.trajectory, "eps_base");
  const std::string eb = num_text(0.8 * eps_free);
  const InversionResult strained =
      solved(spline + ", servo_weight: 10000, sensor_bounds: {eps_base: " + eb + "}}\n");
  EXPECT_LE(column_peak(strained.trajectory, "eps_base"), 0.8 * eps_free * (1 + 1e-4));
  EXPECT_GT(strained.summary.extra.at("objective"), free.summary.extra.at("objective"));
  // Bad spline options are named.
  const std::string base = std::string(kTip);
  test::expect_contains(
      test::error_of([&] { test::request_text(base + "optimal: {parametrisation: splines}\n"); }),
      {"optimal.parametrisation", "transcription or spline"});
  test::expect_contains(test::error_of([&] {
                          test::request_text(base +
                                             "optimal: {parametrisation: spline, "
                                             "spline_coefficients: 3}\n");
                        }),
                        {"spline_coefficients"});
}

TEST(OptimalEffects, CoulombFrictionIsInvertedAndASaturatedActuatorBecomesABound) {
  // Coulomb friction on the hub (smooth Karnopp law): over the whole horizon the hub's inverse
  // is unique, so optimal must equal dae with the friction; the tip on its window converges
  // and replays.
  const std::string friction = "{type: coulomb_friction, input: tau, tau_c: 0.005}";
  const std::string hub = with_effect(kHub, friction, "friction_hub");
  const InversionResult dae = solved(hub + "method: dae\n");
  const InversionResult opt =
      solved(hub + "method: optimal\noptimal: {servo_whole_horizon: true, rest_at_end: false}\n");
  EXPECT_LE(relative_l2(opt.trajectory.u, dae.trajectory.u), 1e-6);
  const InversionResult free = solved(std::string(kHub) + "method: dae\n");
  EXPECT_GT(relative_l2(dae.trajectory.u, free.trajectory.u), 1e-2);  // the friction matters
  const InversionResult tip = solved(with_effect(kTip, friction, "friction_tip"));
  EXPECT_LE(tip.summary.path_error_max, 1e-9);
  EXPECT_LE(tip.summary.replay_error_max, 1e-6);
  // An actuator saturated at 0.11 N m, below the 0.115 N m stable inversion needs: bvp is
  // refused, the transcription's exact path is refused naming the saturation, and the spline's
  // band holds with the input within the limit (the commands pass the saturation's check).
  const std::string sat = with_effect(
      std::string(kTip).replace(std::string(kTip).find("method: optimal"), 15, "method: bvp"),
      "{type: actuator_saturation, input: tau, limit: 0.11}", "saturated");
  test::expect_contains(test::inversion_error<InfeasibleError>(test::request_text(sat)),
                        {"actuator_saturation", "0.11"});
  std::string sat_opt = sat;
  sat_opt.replace(sat_opt.find("method: bvp"), 11, "method: optimal");
  test::expect_contains(test::inversion_error<InfeasibleError>(test::request_text(sat_opt)),
                        {"method optimal", "the actuator_saturation of tau (0.11)"});
  const InversionResult spline = solved(sat_opt + "optimal: {parametrisation: spline}\n");
  EXPECT_LE(spline.summary.peak_inputs[0], 0.11);
  EXPECT_LE(spline.summary.path_error_max, 5e-4 * (1 + 1e-4));
}

TEST(OptimalSpline, TheMemoryCheckCountsItsSensitivitiesAndConstraintRows) {
  // 24 001 samples: the transcription's estimate (2.9 GB) fits the 4 GiB budget; 400 coefficients
  // with three bounded sensors (the sensitivities and SLSQP's dense rows, 0.2 MB per sample) do
  // not, and the request is refused before anything is allocated.
  std::string base = std::string(kTip);
  base.replace(base.find("sample_rate: 500"), 16, "sample_rate: 12000");
  EXPECT_NO_THROW(test::request_text(base));
  test::expect_contains(test::error_of([&] {
                          test::request_text(base +
                                             "optimal: {parametrisation: spline, "
                                             "spline_coefficients: 400, sensor_bounds: {eps_base: "
                                             "1.0e-3, eps_mid: 1.0e-3, w_tip: 0.1}}\n");
                        }),
                        {"method optimal", "samples", "sample_rate"});
}

}  // namespace
}  // namespace flexinv
