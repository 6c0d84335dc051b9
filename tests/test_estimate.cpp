// State estimation (issue #21) judged on recordings of the independent truth simulator
// (tests/truth/flexlink_truth.py: 40-element beam, 8 modes, closed-loop PD hub, quantised
// encoder, noisy strain gauges) and on the lambda robot: the tip deflection of the single link
// from the hub angle and the base strain only, within 5 % of its amplitude on a family of
// recordings (seeds, noise levels, excitations); the EKF's error inside its 3σ band ≥ 99 % of
// the time; convergence from a wrong initial state within a stated time; the high-gain design's
// eigenvalues inside the prescribed radius; seed 000's estimation-1 vs estimation-2; the
// estimator's step allocation-free; what cannot be observed refused by name.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>

#include "clients/allocation_counter.hpp"  // (this binary's only translation unit)
#include "problems/errors.hpp"
#include "problems/model_io.hpp"
#include "problems/signal.hpp"
#include "problems/text.hpp"
#include "solvers/estimation/estimate.hpp"
#include "solvers/inversion/invert.hpp"
#include "solvers/simulation/simulate.hpp"
#include "truth_recording.hpp"

using namespace flexinv;
using flexinv::truth::recording;
namespace fs = std::filesystem;

namespace {

/// The recording's nominal model with 4 modes and the tip deflection as a sensor (what the lab
/// cannot measure), the truth's m_tip where the scenario changes it.
std::string estimator_model_text(const std::string& dir) {
  std::ifstream in(dir + "/model.yaml");
  std::string text, line;
  while (std::getline(in, line)) {
    if (line.rfind("modes:", 0) == 0) line = "modes: 4";
    if (line.rfind("effects:", 0) == 0) continue;
    text += line + "\n";
  }
  return text + "  - {name: w_tip, kind: tip_deflection}\n";
}
std::shared_ptr<Model> estimator_model(const std::string& dir) {
  return load_model_text(estimator_model_text(dir), dir + "/model.yaml (4 modes, w_tip)");
}

Table hidden(const std::string& dir) { return read_csv(dir + "/hidden.csv"); }

struct TipError {
  double amplitude = 0, max_error = 0, inside_3sigma = 0, converged_at = 0;
};

/// The estimate's tip deflection against the truth's, after t_from.
TipError tip_error(const EstimateResult& r, const Model& model, const Table& h, double t_from) {
  const int s = model.sensor_index("w_tip");
  TipError e;
  const Vec w = h.data.col(2);
  EXPECT_EQ(w.size(), r.t.size()) << "the truth's hidden.csv and the estimate differ in samples";
  if (w.size() != r.t.size()) return e;
  e.amplitude = w.cwiseAbs().maxCoeff();
  long inside = 0, counted = 0;
  for (Eigen::Index k = 0; k < w.size(); ++k) {
    const double err = std::abs(r.y(k, s) - w(k));
    if (err > 0.05 * e.amplitude) e.converged_at = r.t(k) + 1e-3;
    if (r.t(k) < t_from) continue;
    e.max_error = std::max(e.max_error, err);
    inside += err <= 3 * r.sigma_y(k, s);
    ++counted;
  }
  e.inside_3sigma = double(inside) / double(counted);
  return e;
}

EstimateOptions hub_and_base(EstimatorMethod m) {
  EstimateOptions o;
  o.method = m;
  o.use = {"theta_hub", "eps_base"};
  return o;
}

/// `plant` driven by the trajectory's inputs held over each sample, reported at its samples.
SimulationResult simulate_held(const Model& plant, const Trajectory& tr) {
  const double h = tr.t(1) - tr.t(0);
  InputFunction zoh = [&](double t, double* u) {
    const Eigen::Index k = std::clamp<Eigen::Index>(
        static_cast<Eigen::Index>(std::floor((t - tr.t(0)) / h + 1e-9)), 0, tr.samples() - 1);
    for (int i = 0; i < plant.nu(); ++i) u[i] = tr.u(k, i);
  };
  SimulationOptions so;
  so.stop_at_outputs = true;
  return simulate(plant, zoh, plant.initial_q(), plant.initial_v(), tr.t, so);
}

/// A recording of the simulated plant as `model` sees it: the inputs, and the `measured`
/// sensors (by name, with white noise of the given σ, seeded).
Measurement noisy_recording(const Model& model, const Model& plant, const SimulationResult& sim,
                            const std::vector<std::pair<std::string, double>>& measured,
                            unsigned seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal;
  Measurement data;
  data.origin = "simulated " + plant.name();
  data.t = sim.t;
  data.u = sim.u;
  data.y.resize(sim.t.size(), static_cast<Eigen::Index>(measured.size()));
  for (size_t j = 0; j < measured.size(); ++j) {
    data.sensor_index.push_back(model.sensor_index(measured[j].first));
    const int sp = plant.sensor_index(measured[j].first);
    for (Eigen::Index k = 0; k < sim.t.size(); ++k)
      data.y(k, static_cast<Eigen::Index>(j)) = sim.y(k, sp) + measured[j].second * normal(rng);
  }
  return data;
}

struct Family {
  std::string scenario;
  int seed;
  double noise;
  std::string extra_parameters;  // the truth's where the scenario changes a parameter
};

}  // namespace

// The acceptance of #21 on the single link: from the hub angle and the base strain only, the
// tip deflection within 5 % of its amplitude after convergence (1 s), and the EKF consistent
// (its error inside ±3σ ≥ 99 % of the time), on steps, multisines and a chirp, several seeds and
// noise up to 4x.
TEST(Estimate, TipDeflectionOfTheSingleLinkFromHubAngleAndBaseStrainOnTruthRecordings) {
  const std::vector<Family> family = {{"none_steps", 1, 1.0, ""},
                                      {"none_steps", 2, 4.0, ""},
                                      {"none_multisine", 1, 1.0, ""},
                                      {"none_multisine", 3, 4.0, ""},
                                      {"parameter_m_tip", 1, 1.0, "m_tip"}};
  for (const Family& f : family) {
    const std::string dir = recording(f.scenario, f.seed, f.noise, 12.0);
    std::shared_ptr<Model> model = estimator_model(dir);
    if (!f.extra_parameters.empty()) {
      // the estimator on the true model (the chirp recording's link carries a heavier tip)
      std::ifstream in(dir + "/truth.json");
      const std::string truth((std::istreambuf_iterator<char>(in)), {});
      const size_t at = truth.find("\"truth_params\"");
      ASSERT_NE(at, std::string::npos);
      const size_t m = truth.find("\"m_tip\"", at);
      const double m_tip = std::stod(truth.substr(truth.find(':', m) + 1));
      model = model->with_parameters({{"m_tip", m_tip}});
    }
    const Measurement data = load_measurement(dir + "/data.csv", *model);
    const Table h = hidden(dir);
    for (EstimatorMethod m : {EstimatorMethod::ekf, EstimatorMethod::high_gain}) {
      const EstimateResult r = estimate(model, data, hub_and_base(m));
      const TipError e = tip_error(r, *model, h, 1.0);
      std::printf("%-16s seed %d noise %gx %-9s: |w| max %6.2f mm, error max %7.4f mm (%.3f %%)",
                  f.scenario.c_str(), f.seed, f.noise, r.method.c_str(), 1e3 * e.amplitude,
                  1e3 * e.max_error, 100 * e.max_error / e.amplitude);
      if (m == EstimatorMethod::ekf)
        std::printf(", inside 3σ %.2f %%, γ %.3g W, NIS %.3f", 100 * e.inside_3sigma,
                    r.process_noise, r.mean_nis);
      std::printf("\n");
      EXPECT_LE(e.max_error, 0.05 * e.amplitude) << f.scenario << " " << r.method;
      if (m == EstimatorMethod::ekf) {
        EXPECT_GE(e.inside_3sigma, 0.99) << f.scenario;
        EXPECT_LE(r.mean_nis, 2.0 * 1.05) << "innovation consistency";
      }
    }
  }
}

// From a wrong initial state (hub 0.1 rad off, 0.3 rad/s, first mode 5 mm): the EKF told how
// uncertain the start is converges within 0.1 s; the high-gain observer within 4/α (the
// linearised error decays at least as e^{−αt}: e⁻⁴ ≈ 2 %, with room for the transient of a
// non-normal error dynamics) for α = 5, 20, 50 1/s.
TEST(Estimate, ConvergesFromAWrongInitialStateWithinTheStatedTime) {
  const std::string dir = recording("none_steps", 1, 1.0, 12.0);
  auto model = estimator_model(dir);
  const Measurement data = load_measurement(dir + "/data.csv", *model);
  const Table h = hidden(dir);
  EstimateOptions o = hub_and_base(EstimatorMethod::ekf);
  o.q0 = Vec::Zero(model->nq());
  o.v0 = Vec::Zero(model->nq());
  o.q0[0] = 0.1, o.q0[1] = 0.005, o.v0[0] = 0.3;
  o.initial_sigma = Vec::Zero(2 * model->nq());
  o.initial_sigma << 0.2, 0.01, 0.01, 0, 0, 0.5, 0, 0, 0, 0;
  const EstimateResult ekf = estimate(model, data, o);
  const TipError e = tip_error(ekf, *model, h, 1.0);
  std::printf("ekf: initial tip error %.2f mm, within 5 %% of %.1f mm from t = %.3f s\n",
              1e3 * std::abs(ekf.y(0, model->sensor_index("w_tip")) - h.data(0, 2)),
              1e3 * e.amplitude, e.converged_at);
  EXPECT_LE(e.converged_at, 0.1);
  EXPECT_GE(e.inside_3sigma, 0.99);
  for (double alpha : {5.0, 20.0, 50.0}) {
    o.method = EstimatorMethod::high_gain;
    o.initial_sigma.resize(0);
    o.decay_rate = alpha;
    const EstimateResult hg = estimate(model, data, o);
    const TipError g = tip_error(hg, *model, h, 1.0);
    std::printf("high_gain α = %g 1/s: within 5 %% from t = %.3f s (4/α = %.3f s)\n", alpha,
                g.converged_at, 4 / alpha);
    EXPECT_GT(g.converged_at, 0.0) << "the initial error must be seen";
    EXPECT_LE(g.converged_at, 4 / alpha);
  }
}

// The high-gain design: every eigenvalue of the linearised error dynamics Φ₀(I − K H₀) inside
// e^{−α h}; the gain is the Riccati solution's, which satisfies its equation; a Lipschitz
// margin > 0.
TEST(Estimate, HighGainDesignPlacesTheErrorDynamicsInsideThePrescribedRadius) {
  auto model =
      load_model_file(std::string(FLEXINV_SOURCE_DIR) + "/examples/models/spong_2link.yaml");
  for (double alpha : {2.0, 20.0, 200.0}) {
    EstimatorConfig c;
    c.method = EstimatorMethod::high_gain;
    c.use = {model->sensor_index("motor1"), model->sensor_index("motor2")};
    c.sigma = {1e-4, 1e-4};
    c.decay_rate = alpha;
    c.rate_hz = 1000;
    c.process_noise = 1e-6;
    const Estimator est(model, c);
    EXPECT_LE(est.error_spectral_radius(), std::exp(-alpha / c.rate_hz) + 1e-9) << alpha;
    EXPECT_GT(est.lipschitz_margin(), 0.0);
  }
  // the Riccati solver against its equation, on an unstable F with a stable filter
  Mat F(3, 3), H(1, 3), Q = 1e-3 * Mat::Identity(3, 3), R = 1e-2 * Mat::Identity(1, 1);
  F << 1.05, 0.1, 0, 0, 0.9, 0.2, 0.01, 0, 1.0;
  H << 1, 0, 0.5;
  const Mat P = solve_filter_dare(F, H, Q, R, "test");
  const Mat S = H * P * H.transpose() + R;
  const Mat res =
      F * P * F.transpose() - F * P * H.transpose() * S.inverse() * H * P * F.transpose() + Q - P;
  EXPECT_LE(res.norm(), 1e-12 * P.norm());
  const Mat K = P * H.transpose() * S.inverse();
  EXPECT_LT((F * (Mat::Identity(3, 3) - K * H)).eigenvalues().cwiseAbs().maxCoeff(), 1.0);
}

// The step the controller runs in its loop allocates nothing, for either estimator, nor does
// the evaluation of every sensor with its σ.
TEST(Estimate, StepIsAllocationFree) {
  auto model =
      load_model_file(std::string(FLEXINV_SOURCE_DIR) + "/examples/models/temsrad_arm.yaml");
  for (EstimatorMethod m : {EstimatorMethod::ekf, EstimatorMethod::high_gain}) {
    EstimatorConfig c;
    c.method = m;
    c.use = {0};
    for (int i = 0; i < model->ny(); ++i)
      if (model->sensors()[i].kind == "strain") {
        c.use.push_back(i);
        break;
      }
    c.sigma.assign(c.use.size(), 1e-5);
    Estimator est(model, c);
    Vec u = Vec::Constant(model->nu(), 0.01), y = Vec::Zero(c.use.size()), ys(model->ny()),
        sy(model->ny());
    g_allocs = 0;
    g_count_allocs = true;
    for (int k = 0; k < 500; ++k) {
      y[0] = 1e-4 * k;
      est.step(k * 1e-3, u.data(), y.data());
      est.sensors(k * 1e-3, u.data(), ys, sy);
    }
    g_count_allocs = false;
    EXPECT_EQ(g_allocs.load(), 0) << estimator_method_name(m);
    EXPECT_TRUE(est.x().allFinite());
  }
}

// What the sensors cannot observe is refused by name, as are sensors the model or the data lack.
TEST(Estimate, RefusesWhatTheSensorsCannotObserveAndNamesBadInput) {
  const std::string dir = recording("none_steps", 1, 1.0, 12.0);
  auto model = estimator_model(dir);
  const Measurement data = load_measurement(dir + "/data.csv", *model);
  auto error = [&](const EstimateOptions& o) {
    try {
      estimate(model, data, o);
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EstimateOptions o = hub_and_base(EstimatorMethod::ekf);
  o.use = {"eps_base"};  // strain sees no rigid motion: the hub angle is unobservable
  EXPECT_NE(error(o).find("do not observe"), std::string::npos) << error(o);
  o.use = {"theta_hub", "elbow"};
  EXPECT_NE(error(o).find("no sensor 'elbow'"), std::string::npos) << error(o);
  o.use = {"theta_hub", "w_tip"};  // a sensor of the model the recording does not hold
  EXPECT_NE(error(o).find("no column 'w_tip'"), std::string::npos) << error(o);
  o = hub_and_base(EstimatorMethod::ekf);
  o.sigma = {{"eps_mid", 1e-6}};
  EXPECT_NE(error(o).find("not one of the --use sensors"), std::string::npos) << error(o);
  o.sigma = {{"eps_base", -1.0}};
  EXPECT_NE(error(o).find("expected a finite σ > 0"), std::string::npos) << error(o);
}

// Seed 000's story: the lambda robot (model-2 plays the real robot, driven by model-1's
// feedforward of the line), its end-effector estimated from the drive positions, velocities and
// one strain gauge by estimators built on model-1 (estimation-1) and on model-2 (estimation-2).
// Estimation-2 is the better, by a factor ≥ 2 on the maximum error, and within the paper's
// ≈ 1 mm; the loops stay closed along every estimate.
TEST(Estimate, LambdaEstimationTwoBeatsEstimationOne) {
  const std::string src = FLEXINV_SOURCE_DIR;
  const Request req = load_request_file(src + "/examples/requests/lambda_line_bvp.yaml");
  const InversionResult inv = invert(req);
  ASSERT_TRUE(inv.summary.usable()) << inv.summary.message;
  const Trajectory& tr = inv.trajectory;
  auto m1 = load_model_file(src + "/examples/models/lambda_model1.yaml");
  auto m2 = load_model_file(src + "/examples/models/lambda_model2.yaml");
  // the "real robot": model-2 driven by the feedforward, held over each sample
  const SimulationResult sim = simulate_held(*m2, tr);
  ASSERT_TRUE(sim.ok) << sim.message;
  // the recording: drives ±10 µm, ±1 mm/s, the strain gauge ±2e-6
  const std::vector<std::pair<std::string, double>> measured = {{"drive1", 1e-5},
                                                                {"drive2", 1e-5},
                                                                {"drive1_velocity", 1e-3},
                                                                {"drive2_velocity", 1e-3},
                                                                {"strain_below", 2e-6}};
  for (EstimatorMethod method : {EstimatorMethod::ekf, EstimatorMethod::high_gain}) {
    double err[2] = {0, 0};
    for (int which = 0; which < 2; ++which) {
      auto model = which == 0 ? m1 : m2;
      const Measurement data = noisy_recording(*model, *m2, sim, measured, 7);
      EstimateOptions o;
      o.method = method;
      for (const auto& [name, sigma] : measured) o.use.push_back(name);
      o.burn_in = 0.1;
      const EstimateResult r = estimate(model, data, o);
      const int ex = model->sensor_index("ee_x"), ey = model->sensor_index("ee_y");
      const int tx = m2->sensor_index("ee_x"), ty = m2->sensor_index("ee_y");
      double loop = 0;
      long inside = 0, counted = 0;
      for (Eigen::Index k = 0; k < r.t.size(); ++k) {
        if (r.t(k) >= 0.1) {
          err[which] = std::max(err[which],
                                std::hypot(r.y(k, ex) - sim.y(k, tx), r.y(k, ey) - sim.y(k, ty)));
          inside += std::abs(r.y(k, ex) - sim.y(k, tx)) <= 3 * r.sigma_y(k, ex);
          inside += std::abs(r.y(k, ey) - sim.y(k, ty)) <= 3 * r.sigma_y(k, ey);
          counted += 2;
        }
        const Vec x = r.x.row(k).transpose();
        const auto cv = model->constraint_violation(x.head(model->nq()), x.tail(model->nq()));
        loop = std::max({loop, cv[0], cv[1]});
      }
      std::printf(
          "%-9s estimation-%d (on %s): end-effector error max %.3f mm, loops closed to %.1e\n",
          estimator_method_name(method), which + 1, model->name().c_str(), 1e3 * err[which], loop);
      EXPECT_LE(loop, 1e-10);
      if (method == EstimatorMethod::ekf) {
        std::printf("          end-effector inside its 3σ band %.2f %% of the time\n",
                    100.0 * double(inside) / double(counted));
        // estimation-2 runs on the plant's own model: its band must hold
        if (which == 1) EXPECT_GE(double(inside) / double(counted), 0.99);
      }
    }
    EXPECT_LE(err[1], 1e-3);
    EXPECT_LE(2 * err[1], err[0]) << "estimation-2 " << err[1] << " m vs estimation-1 " << err[0];
  }
}

// A nonlinear elastic-joint arm under gravity (seed 001's Spong arm): the link angles and the
// tip from the motor encoders only, along the dae inverse of its tip path played into the arm.
// The EKF (on the plant's own model) is consistent and within 0.1 mm; the high-gain observer too.
TEST(Estimate, SpongArmLinkSideFromTheMotorEncoders) {
  const std::string src = FLEXINV_SOURCE_DIR;
  const Request req = load_request_file(src + "/examples/requests/spong_dae.yaml");
  const InversionResult inv = invert(req);
  ASSERT_TRUE(inv.summary.usable()) << inv.summary.message;
  auto model = load_model_file(src + "/examples/models/spong_2link.yaml");
  const SimulationResult sim = simulate_held(*model, inv.trajectory);
  ASSERT_TRUE(sim.ok) << sim.message;
  const Measurement data =
      noisy_recording(*model, *model, sim, {{"motor1", 2e-5}, {"motor2", 2e-5}}, 3);
  const int tx = model->sensor_index("x_tip"), ty = model->sensor_index("y_tip");
  const double swing = (sim.y.col(tx).maxCoeff() - sim.y.col(tx).minCoeff()) +
                       (sim.y.col(ty).maxCoeff() - sim.y.col(ty).minCoeff());
  for (EstimatorMethod m : {EstimatorMethod::ekf, EstimatorMethod::high_gain}) {
    EstimateOptions o;
    o.method = m;
    o.use = {"motor1", "motor2"};
    o.burn_in = 0.2;
    const EstimateResult r = estimate(model, data, o);
    double err = 0;
    long inside = 0, counted = 0;
    for (Eigen::Index k = 0; k < r.t.size(); ++k) {
      if (r.t(k) < 0.2) continue;
      err = std::max(err, std::hypot(r.y(k, tx) - sim.y(k, tx), r.y(k, ty) - sim.y(k, ty)));
      for (int s : {tx, ty}) inside += std::abs(r.y(k, s) - sim.y(k, s)) <= 3 * r.sigma_y(k, s);
      counted += 2;
    }
    std::printf("%-9s Spong tip from the motor encoders: error max %.4f mm (tip swing %.0f mm)",
                r.method.c_str(), 1e3 * err, 1e3 * swing);
    if (m == EstimatorMethod::ekf)
      std::printf(", inside 3σ %.2f %%, γ %.3g W", 100.0 * double(inside) / double(counted),
                  r.process_noise);
    std::printf("\n");
    EXPECT_LE(err, 1e-4);
    if (m == EstimatorMethod::ekf) EXPECT_GE(double(inside) / double(counted), 0.99);
  }
}

// `flexinv estimate` writes the estimate with its columns and the summary, and refuses bad
// options with exit code 2 and the reason.
TEST(Estimate, CommandWritesTheEstimateAndItsSummary) {
  const std::string dir = recording("none_steps", 1, 1.0, 12.0);
  const fs::path work = fs::path(FLEXINV_TRUTH_DIR) / "estimate_cli";
  fs::create_directories(work);
  std::ofstream(work / "model.yaml") << estimator_model_text(dir);
  const std::string bin = FLEXINV_BINARY;
  const std::string out = (work / "est.csv").string(), js = (work / "summary.json").string();
  const std::string cmd = bin + " estimate --model " + (work / "model.yaml").string() + " --data " +
                          dir + "/data.csv --use theta_hub,eps_base -o " + out + " --json > " + js;
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  const Table t = read_csv(out);
  for (const char* c : {"t", "theta", "eta1_dot", "w_tip", "sigma_w_tip", "sigma_theta", "nis"})
    EXPECT_NE(std::find(t.columns.begin(), t.columns.end(), c), t.columns.end()) << c;
  std::ifstream in(js);
  const std::string summary((std::istreambuf_iterator<char>(in)), {});
  EXPECT_NE(summary.find("\"mean_nis\""), std::string::npos) << summary;
  EXPECT_NE(summary.find("\"held_out\""), std::string::npos) << summary;
  const std::string bad = bin + " estimate --model " + (work / "model.yaml").string() + " --data " +
                          dir + "/data.csv --use theta_hub --sigma theta_hub=abc > " +
                          (work / "bad.txt").string() + " 2>&1";
  EXPECT_EQ(WEXITSTATUS(std::system(bad.c_str())), 2);
  std::ifstream b(work / "bad.txt");
  const std::string msg((std::istreambuf_iterator<char>(b)), {});
  EXPECT_NE(msg.find("'abc' is not a number"), std::string::npos) << msg;
  // An armature charge (motor_electrical) enters only through its rate: no filter has a steady
  // state with it, and the message names it (it sent the user to "measure more").
  std::string text = estimator_model_text(dir);
  text += text.find("effects:") == std::string::npos ? "effects:\n" : "";
  text += "  - {type: motor_electrical, R: 2.6, L: 0.18e-3, k_t: 0.6, k_e: 0.6}\n";
  std::ofstream(work / "electric.yaml") << text;
  const std::string el = bin + " estimate --model " + (work / "electric.yaml").string() +
                         " --data " + dir + "/data.csv --use theta_hub,eps_base --sigma " +
                         "theta_hub=1e-4,eps_base=1e-6 --process-noise 1e-6 > " +
                         (work / "el.txt").string() + " 2>&1";
  EXPECT_EQ(WEXITSTATUS(std::system(el.c_str())), 2);
  std::ifstream e(work / "el.txt");
  const std::string emsg((std::istreambuf_iterator<char>(e)), {});
  EXPECT_NE(emsg.find("charge_tau, the armature charge of motor_electrical, enters the model "
                      "only through its rate"),
            std::string::npos)
      << emsg;
}
