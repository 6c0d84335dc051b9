// Model evaluation (residual, residual + full Jacobian), forward simulation and inversion.
//
// Baselines in the same run: the plain residual evaluation of each model (a Jacobian costs
// `jac_per_residual` residuals), real time for the simulation (`realtime_factor` = simulated
// seconds per wall-clock second), and the rigid inversion of the same request for `dae`
// (`per_rigid` = dae time / rigid time, both measured here).
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <vector>

#include "problems/model_io.hpp"
#include "problems/request.hpp"
#include "solvers/estimation/estimator.hpp"
#include "solvers/inversion/invert.hpp"
#include "solvers/inversion/servo_constraints.hpp"
#include "solvers/simulation/simulate.hpp"

using namespace flexinv;

namespace {

std::shared_ptr<Model> model(const std::string& name) {
  static std::map<std::string, std::shared_ptr<Model>> cache;
  auto& m = cache[name];
  if (!m)
    m = load_model_file(std::string(FLEXINV_SOURCE_DIR) + "/examples/models/" + name + ".yaml");
  return m;
}

struct Point {
  Vec q, v, a, u;
};
Point point(const Model& m) {
  Point p{m.initial_q(), Vec::Constant(m.nq(), 0.3), Vec::Constant(m.nq(), -0.2),
          Vec::Constant(m.nu(), 0.1)};
  for (int i = 0; i < m.nq(); ++i)
    if (m.coordinate_units()[i] == "m") p.q[i] += 1e-3;
  return p;
}

void BM_Residual(benchmark::State& st, const char* name) {
  auto m = model(name);
  Point p = point(*m);
  Vec r(m->nq());
  for (auto _ : st) {
    m->residual(0.0, p.q.data(), p.v.data(), p.a.data(), p.u.data(), r.data());
    benchmark::DoNotOptimize(r.data());
  }
  st.counters["nq"] = m->nq();
}

/// Seconds per plain residual evaluation at p (the baseline other rows are counted in).
double residual_seconds(const Model& m, const Point& p) {
  Vec r(m.nq());
  const int reps = 20000;
  auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < reps; ++i) {
    m.residual(0.0, p.q.data(), p.v.data(), p.a.data(), p.u.data(), r.data());
    benchmark::DoNotOptimize(r.data());
  }
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / reps;
}

void BM_ResidualJacobian(benchmark::State& st, const char* name) {
  auto m = model(name);
  Point p = point(*m);
  Mat Jq, Jv, Ja, Ju;
  const double res_s = residual_seconds(*m, p);  // same-run baseline
  auto t1 = std::chrono::steady_clock::now();
  for (auto _ : st) {
    m->residual_jacobians(0.0, p.q, p.v, p.a, p.u, &Jq, &Jv, &Ja, &Ju);
    benchmark::DoNotOptimize(Jq.data());
  }
  const double jac_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count() /
      static_cast<double>(st.iterations());
  st.counters["nq"] = m->nq();
  st.counters["residual_ns"] = res_s * 1e9;
  st.counters["jac_per_residual"] = jac_s / res_s;
}

// One evaluation of the servo constraints of an output (the Spong arm's tip: relative degree 4,
// the accelerations and their first two time derivatives by Taylor jets, the tip's jets to order
// 4; the Sawyer's hand: relative degree 3), their exact Jacobian in [x; u] (dual jets), and the
// joint form's evaluation that the dae samples of a flat output take instead (the acceleration
// coefficients given: one residual pass, one sensor pass): what the dae inversion spends most of
// its time on; the plain residual is the baseline.
enum class ServoPart { residual, jacobian, joint };
void BM_ServoConstraints(benchmark::State& st, const char* name, std::vector<std::string> outputs,
                         ServoPart part) {
  auto m = model(name);
  Point p = point(*m);
  std::vector<int> out;
  for (const std::string& o : outputs) out.push_back(m->sensor_index(o));
  Vec x(2 * m->nq());
  x << p.q, p.v;
  ServoConstraints sv(m, out, x, p.u);
  Mat Yd = Mat::Zero(static_cast<Eigen::Index>(out.size()), sv.max_relative_degree() + 1);
  const double res_s = residual_seconds(*m, p);
  const Vec alpha = sv.motion_coefficients(x, p.u);
  Vec G(sv.p() + sv.m() + alpha.size());
  auto t1 = std::chrono::steady_clock::now();
  for (auto _ : st) {
    if (part == ServoPart::jacobian) {
      Mat J = sv.jacobian(x, p.u);
      benchmark::DoNotOptimize(J.data());
    } else if (part == ServoPart::joint) {
      sv.joint_residual(Yd, x, p.u, alpha, G);
      benchmark::DoNotOptimize(G.data());
    } else {
      Vec F = sv.residual(Yd, x, p.u);
      benchmark::DoNotOptimize(F.data());
    }
  }
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count() /
                   static_cast<double>(st.iterations());
  st.counters["per_residual"] = s / res_s;
}

// Single flexible link, 4 modes (OSU arm), 20 s at 1 kHz output, smooth torque.
void BM_SimulateSingleLink(benchmark::State& st) {
  auto m = model("osu_arm");
  const double T = 20.0, rate = 1000.0;
  Vec t = Vec::LinSpaced(static_cast<Eigen::Index>(T * rate) + 1, 0.0, T);
  InputFunction u = [](double tt, double* out) {
    out[0] = 0.05 * std::sin(2 * M_PI * 0.5 * tt) + 0.02 * std::sin(2 * M_PI * 3.1 * tt);
  };
  SimulationResult r;
  for (auto _ : st) {
    r = simulate(*m, u, m->initial_q(), m->initial_v(), t, {});
    benchmark::DoNotOptimize(r.q.data());
  }
  st.counters["modes"] = m->nq() - 1;
  st.counters["steps"] = static_cast<double>(r.steps);
  st.counters["jac_evals"] = static_cast<double>(r.jacobian_evals);
  st.counters["realtime_factor"] =
      benchmark::Counter(T, benchmark::Counter::kIsIterationInvariantRate);
  if (!r.ok) st.SkipWithError(r.message.c_str());
}

// Inversion of seed 001's flexible-joint arm: 2 s path at 1 kHz output (2501 samples with the
// 0.5 s post-actuation), no replay. The rigid inverse of the same request is the baseline.
Request spong_request(const std::string& method) {
  Request r =
      load_request_file(std::string(FLEXINV_SOURCE_DIR) + "/examples/requests/spong_dae.yaml");
  r.method = method;
  r.replay = false;
  return r;
}
double seconds_per_solve(const Request& req, int reps) {
  auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < reps; ++i) benchmark::DoNotOptimize(invert(req).trajectory.u.data());
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / reps;
}
// Seconds per plain residual evaluation at the states of trajectory `tr` (its samples in turn,
// accelerations by central differences of its velocities, packed before timing): every call at
// a new point, as the solve's evaluations are — the sin/cos of each new angle computed (the
// residual timed at one point repeatedly, residual_seconds, finds them remembered,
// problems/trig.hpp).
double residual_seconds_along(const Model& m, const Trajectory& tr) {
  const int n = m.nq(), nu = m.nu();
  const Eigen::Index N = tr.samples();
  const int stride = 3 * n + nu;
  std::vector<double> packed(static_cast<size_t>(N * stride));
  for (Eigen::Index k = 0; k < N; ++k) {
    double* p = packed.data() + k * stride;
    const Eigen::Index kp = std::min(k + 1, N - 1), km = std::max<Eigen::Index>(k - 1, 0);
    for (int i = 0; i < n; ++i) {
      p[i] = tr.q(k, i);
      p[n + i] = tr.v(k, i);
      p[2 * n + i] = (tr.v(kp, i) - tr.v(km, i)) / (tr.t[kp] - tr.t[km]);
    }
    for (int i = 0; i < nu; ++i) p[3 * n + i] = tr.u(k, i);
  }
  Vec r(n);
  auto t0 = std::chrono::steady_clock::now();
  for (Eigen::Index k = 0; k < N; ++k) {
    const double* p = packed.data() + k * stride;
    m.residual(tr.t[k], p, p + n, p + 2 * n, p + 3 * n, r.data());
    benchmark::DoNotOptimize(r.data());
  }
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() /
         static_cast<double>(N);
}

void BM_InvertFlexibleJointArm(benchmark::State& st, const std::string& method) {
  Request req = spong_request(method);
  InversionResult r;
  // Per sample in plain residual evaluations of the same model (#22: dae ≤ 20): each solve is
  // followed by a timing of the residual, the fastest of each kept (this VM's speed drifts
  // within minutes: a residual timed in another row is no baseline). Two units: the residual at
  // one point repeatedly (`per_sample_residuals`, the strict one: its sin/cos remembered), and
  // the residual at the solve's own samples in turn (`per_sample_new_point_residuals`: each at a
  // new point, as the solve's are). The median over the solves of each solve's own ratio
  // (`..._median`) is less sensitive to the VM's drift than the fastest over the fastest.
  const Point p = point(*req.model);
  double fastest = INFINITY, residual = INFINITY, along = INFINITY, total = 0;
  std::vector<double> ratio, ratio_along;
  for (auto _ : st) {
    const auto t1 = std::chrono::steady_clock::now();
    r = invert(req);
    benchmark::DoNotOptimize(r.trajectory.u.data());
    const double solve =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
    total += solve;
    fastest = std::min(fastest, solve);
    st.PauseTiming();
    const double per_sample = solve / static_cast<double>(r.trajectory.samples());
    const double res = residual_seconds(*req.model, p);
    const double res_along = residual_seconds_along(*req.model, r.trajectory);
    residual = std::min(residual, res);
    along = std::min(along, res_along);
    ratio.push_back(per_sample / res);
    ratio_along.push_back(per_sample / res_along);
    st.ResumeTiming();
  }
  auto median = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.empty() ? NAN : v[v.size() / 2];
  };
  const double s = total / static_cast<double>(st.iterations());
  const double samples = static_cast<double>(r.trajectory.samples());
  st.counters["samples"] = samples;
  st.counters["per_sample_residuals"] = fastest / samples / residual;
  st.counters["per_sample_residuals_median"] = median(ratio);
  st.counters["per_sample_new_point_residuals"] = fastest / samples / along;
  st.counters["per_sample_new_point_residuals_median"] = median(ratio_along);
  st.counters["residual_ns"] = residual * 1e9;
  st.counters["new_point_residual_ns"] = along * 1e9;
  st.counters["path_error_max"] = r.summary.path_error_max;
  if (method != "rigid") {
    const double rigid_s = seconds_per_solve(spong_request("rigid"), 5);
    st.counters["rigid_ms"] = rigid_s * 1e3;
    st.counters["per_rigid"] = s / rigid_s;
  }
  if (!r.summary.usable()) st.SkipWithError(r.summary.message.c_str());
}

}  // namespace

/// One estimator step (correct + predict at 1 kHz) measuring `use`, against the plain residual
/// evaluation of the same model in the same run (`per_residual`). Issue #21: ≤ 20 µs.
void BM_EstimatorStep(benchmark::State& st, const char* name, EstimatorMethod method,
                      std::vector<std::string> use) {
  auto m = model(name);
  EstimatorConfig c;
  c.method = method;
  c.rate_hz = 1000;
  for (const std::string& s : use) c.use.push_back(m->sensor_index(s));
  c.sigma.assign(use.size(), 1e-5);
  Estimator est(m, c);
  Vec u = Vec::Constant(m->nu(), 0.01), y = Vec::Zero(static_cast<Eigen::Index>(use.size()));
  const double res_s = residual_seconds(*m, point(*m));  // same-run baseline
  double t = 0;
  auto t1 = std::chrono::steady_clock::now();
  for (auto _ : st) {
    est.step(t, u.data(), y.data());
    t += 1e-3;
    benchmark::DoNotOptimize(est.x().data());
  }
  const double step_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count() /
      static_cast<double>(st.iterations());
  st.counters["nq"] = m->nq();
  st.counters["substeps"] = est.substeps();
  st.counters["step_us"] = step_s * 1e6;
  st.counters["per_residual"] = step_s / res_s;
}

BENCHMARK_CAPTURE(BM_Residual, temsrad_3modes, "temsrad_arm");
BENCHMARK_CAPTURE(BM_Residual, osu_4modes, "osu_arm");
BENCHMARK_CAPTURE(BM_Residual, spong_2link, "spong_2link");
BENCHMARK_CAPTURE(BM_Residual, flexible_2link, "flexible_2link");
BENCHMARK_CAPTURE(BM_Residual, chain3, "chain3");
BENCHMARK_CAPTURE(BM_Residual, lambda_model1, "lambda_model1");
BENCHMARK_CAPTURE(BM_Residual, lambda_model2, "lambda_model2");
BENCHMARK_CAPTURE(BM_Residual, sawyer_3dof_elastic, "sawyer_3dof_elastic");
BENCHMARK_CAPTURE(BM_Residual, sawyer_7dof_elastic, "sawyer_7dof_elastic");
BENCHMARK_CAPTURE(BM_ResidualJacobian, temsrad_3modes, "temsrad_arm");
BENCHMARK_CAPTURE(BM_ResidualJacobian, osu_4modes, "osu_arm");
BENCHMARK_CAPTURE(BM_ResidualJacobian, spong_2link, "spong_2link");
BENCHMARK_CAPTURE(BM_ResidualJacobian, flexible_2link, "flexible_2link");
BENCHMARK_CAPTURE(BM_ResidualJacobian, chain3, "chain3");
BENCHMARK_CAPTURE(BM_ResidualJacobian, lambda_model1, "lambda_model1");
BENCHMARK_CAPTURE(BM_ResidualJacobian, lambda_model2, "lambda_model2");
BENCHMARK_CAPTURE(BM_ResidualJacobian, sawyer_3dof_elastic, "sawyer_3dof_elastic");
BENCHMARK_CAPTURE(BM_ResidualJacobian, sawyer_7dof_elastic, "sawyer_7dof_elastic");
BENCHMARK_CAPTURE(BM_EstimatorStep, ekf_osu_link_4modes, "osu_arm", EstimatorMethod::ekf,
                  {"theta_hub", "eps_base"})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_EstimatorStep, high_gain_osu_link_4modes, "osu_arm",
                  EstimatorMethod::high_gain, {"theta_hub", "eps_base"})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_EstimatorStep, ekf_spong_2link, "spong_2link", EstimatorMethod::ekf,
                  {"motor1", "motor2"})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_EstimatorStep, high_gain_spong_2link, "spong_2link",
                  EstimatorMethod::high_gain, {"motor1", "motor2"})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_EstimatorStep, ekf_lambda_model2, "lambda_model2", EstimatorMethod::ekf,
                  {"drive1", "drive2", "drive1_velocity", "drive2_velocity", "strain_below"})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_ServoConstraints, residual_spong_tip, "spong_2link", {"x_tip", "y_tip"},
                  ServoPart::residual);
BENCHMARK_CAPTURE(BM_ServoConstraints, joint_spong_tip, "spong_2link", {"x_tip", "y_tip"},
                  ServoPart::joint);
BENCHMARK_CAPTURE(BM_ServoConstraints, jacobian_spong_tip, "spong_2link", {"x_tip", "y_tip"},
                  ServoPart::jacobian);
BENCHMARK_CAPTURE(BM_ServoConstraints, residual_sawyer_hand, "sawyer_3dof_elastic",
                  {"hand_x", "hand_y", "hand_z"}, ServoPart::residual);
BENCHMARK_CAPTURE(BM_ServoConstraints, jacobian_sawyer_hand, "sawyer_3dof_elastic",
                  {"hand_x", "hand_y", "hand_z"}, ServoPart::jacobian);
BENCHMARK(BM_SimulateSingleLink)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK_CAPTURE(BM_InvertFlexibleJointArm, rigid, "rigid")
    ->Unit(benchmark::kMillisecond)
    ->Iterations(5);
BENCHMARK_CAPTURE(BM_InvertFlexibleJointArm, dae, "dae")
    ->Unit(benchmark::kMillisecond)
    ->Iterations(11);

BENCHMARK_MAIN();
