// The diagnosis on lab-like recordings with a hidden effect, made by an independent truth
// simulator (tests/truth/flexlink_truth.py: 40-element beam, 8 modes, closed-loop PD hub at
// 1 kHz, sensor noise and quantisation, Karnopp stick-slip): for each effect identifier the
// verdict names it, the fitted parameters are within 20 % of the truth, and the model file
// written by --apply scores at least 50 % better on the held-out blocks. Recordings without a
// hidden effect give "none"; two hidden effects are found in two rounds.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>

#include "problems/model_io.hpp"
#include "problems/yaml_field.hpp"
#include "solvers/identification/diagnose.hpp"
#include "solvers/simulation/simulate.hpp"
#include "test_support.hpp"

using namespace flexinv;
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

/// Generates (once per test run) the recording of a scenario; returns its directory.
std::string recording(const std::string& scenario) {
  const fs::path dir = fs::path(FLEXINV_TRUTH_DIR) / scenario;
  fs::create_directories(dir);
  const std::string cmd = "/usr/bin/python3 " + std::string(FLEXINV_SOURCE_DIR) +
                          "/tests/truth/flexlink_truth.py --no-replay --scenario " + scenario +
                          " --out " + dir.string() + " > " + (dir / "generator.log").string() +
                          " 2>&1";
  EXPECT_EQ(std::system(cmd.c_str()), 0) << cmd;
  return dir.string();
}

json read_json(const std::string& path) {
  std::ifstream in(path);
  return json::parse(in);
}

std::vector<char> mask_of(const Vec& t, const std::vector<std::pair<double, double>>& blocks) {
  std::vector<char> m(static_cast<size_t>(t.size()), 0);
  for (Eigen::Index k = 0; k < t.size(); ++k)
    for (const auto& [a, b] : blocks)
      if (t(k) >= a && t(k) < b) m[k] = 1;
  return m;
}

double parameter(const Finding& f, const std::string& name) {
  for (const auto& [k, v] : f.parameters)
    if (k == name) return v;
  ADD_FAILURE() << f.effect << " has no fitted parameter " << name;
  return std::nan("");
}

/// One round: diagnose `model_file` against the recording; writes the applied model next to it.
struct Round {
  Diagnosis d;
  std::string applied;  ///< file written (empty if the verdict is none)
};

Round diagnose_round(const std::string& dir, const std::string& model_file,
                     const std::string& out) {
  auto model = load_model_file(model_file);
  Measurement data = load_measurement(dir + "/data.csv", *model);
  DiagnoseOptions o;
  Round r{diagnose(read_text_file(model_file), model_file, data, o), ""};
  if (r.d.verdict != "none") {
    r.applied = dir + "/" + out;
    std::ofstream(r.applied) << r.d.findings.front().model_yaml;
    // Apply = the written file: it validates and scores as the diagnosis said, and it halves the
    // held-out score at least.
    auto applied = load_model_file(r.applied);
    ValidateOptions vo;
    vo.score_mask = mask_of(data.t, r.d.score_blocks);
    const double after = validate(*applied, data, vo).score;
    EXPECT_NEAR(after, r.d.findings.front().score_after, 1e-12);
    EXPECT_LE(after, 0.5 * r.d.baseline.score)
        << r.d.verdict << ": score " << r.d.baseline.score << " -> " << after;
  }
  return r;
}

struct Case {
  std::string scenario, effect;
  /// (truth parameter, fitted parameter): the truth value is divided by `divide_by` (for
  /// motor_electrical only k_t/R is observable, the fit holds R = 1).
  std::vector<std::pair<std::string, std::string>> checks;
  std::string divide_by;
};

void PrintTo(const Case& c, std::ostream* os) { *os << c.scenario; }

class HiddenEffect : public ::testing::TestWithParam<Case> {};

}  // namespace

TEST_P(HiddenEffect, IsNamedFittedAndApplied) {
  const Case& c = GetParam();
  const std::string dir = recording(c.scenario);
  const json truth = read_json(dir + "/truth.json");
  Round r = diagnose_round(dir, dir + "/model.yaml", "applied.yaml");
  const Diagnosis& d = r.d;
  ASSERT_EQ(d.verdict, c.effect) << d.verdict_reason;
  ASSERT_FALSE(d.findings.empty());
  const Finding& top = d.findings.front();
  EXPECT_GE(top.improvement, 0.5);
  EXPECT_FALSE(top.evidence.empty());
  ASSERT_EQ(truth["effects"].size(), 1u);
  const json& tp = truth["effects"][0]["parameters"];
  const double div = c.divide_by.empty() ? 1.0 : tp[c.divide_by].get<double>();
  for (const auto& [truth_name, fit_name] : c.checks) {
    const double want =
        (truth_name.rfind("gains.", 0) == 0 ? tp["gains"][truth_name.substr(6)].get<double>()
                                            : tp[truth_name].get<double>()) /
        (truth_name == "k_t" ? div : 1.0);
    const double got = parameter(top, fit_name);
    EXPECT_NEAR(got, want, 0.2 * std::abs(want)) << c.effect << "." << fit_name;
  }
  if (c.effect == "sensor_offset") EXPECT_EQ(top.target, tp["sensor"].get<std::string>());
  // The applied model: diagnosing it again finds nothing more.
  Round again = diagnose_round(dir, r.applied, "applied2.yaml");
  EXPECT_EQ(again.d.verdict, "none") << again.d.verdict_reason;
}

INSTANTIATE_TEST_SUITE_P(
    Diagnose, HiddenEffect,
    ::testing::Values(
        Case{"coulomb_friction", "coulomb_friction", {{"tau_c", "tau_c"}}, ""},
        Case{"viscous_friction", "viscous_friction", {{"b", "b"}}, ""},
        Case{"input_delay", "input_delay", {{"d", "d"}}, ""},
        Case{"actuator_saturation", "actuator_saturation", {{"limit", "limit"}}, ""},
        Case{"motor_electrical", "motor_electrical", {{"k_t", "k_t"}, {"k_e", "k_e"}}, "R"},
        Case{"extra_mode",
             "extra_mode",
             {{"frequency", "frequency"}, {"zeta", "zeta"}, {"gains.eps_base", "gain:eps_base"}},
             ""},
        Case{"amplitude_dependent_stiffness",
             "amplitude_dependent_stiffness",
             {{"kappa", "kappa"}},
             ""},
        Case{"sensor_offset", "sensor_offset", {{"offset", "offset"}}, ""},
        Case{"parameter_E", "parameter:E", {{"E", "E"}}, ""},
        Case{"parameter_m_tip", "parameter:m_tip", {{"m_tip", "m_tip"}}, ""},
        Case{"parameter_J_hub", "parameter:J_hub", {{"J_hub", "J_hub"}}, ""},
        Case{"parameter_zeta", "parameter:zeta", {{"zeta", "zeta"}}, ""},
        Case{"backlash", "backlash", {{"width", "width"}, {"J_motor", "J_motor"}}, ""}),
    [](const ::testing::TestParamInfo<Case>& i) { return i.param.scenario; });

class NoHiddenEffect : public ::testing::TestWithParam<std::string> {};

TEST_P(NoHiddenEffect, VerdictIsNone) {
  const std::string dir = recording(GetParam());
  Round r = diagnose_round(dir, dir + "/model.yaml", "applied.yaml");
  EXPECT_EQ(r.d.verdict, "none") << r.d.verdict_reason;
  EXPECT_LT(r.d.baseline.score, 0.05);  // noise only: the model explains the recording
}

INSTANTIATE_TEST_SUITE_P(Diagnose, NoHiddenEffect,
                         ::testing::Values("none_steps", "none_multisine"));

TEST(Diagnose, TwoHiddenEffectsAreFoundInTwoRounds) {
  const std::string dir = recording("two_effects");
  Round first = diagnose_round(dir, dir + "/model.yaml", "round1.yaml");
  Round second = diagnose_round(dir, first.applied, "round2.yaml");
  std::set<std::string> found = {first.d.verdict, second.d.verdict};
  EXPECT_EQ(found, (std::set<std::string>{"coulomb_friction", "extra_mode"}))
      << first.d.verdict << ", then " << second.d.verdict;
  ASSERT_FALSE(second.applied.empty());
  Round third = diagnose_round(dir, second.applied, "round3.yaml");
  EXPECT_EQ(third.d.verdict, "none") << third.d.verdict_reason;
}

TEST(Diagnose, DataErrorsNameTheFileColumnAndRow) {
  auto model = load_model_file(test::example("models/temsrad_arm.yaml"));
  const fs::path dir = fs::path(FLEXINV_TRUTH_DIR) / "bad";
  fs::create_directories(dir);
  auto write = [&](const std::string& name, const std::string& text) {
    std::ofstream((dir / name).string()) << text;
    return (dir / name).string();
  };
  std::string rows;
  for (int i = 0; i < 100; ++i) rows += std::to_string(0.001 * i) + ",0,0\n";
  test::expect_contains(
      test::error_of(
          [&] { load_measurement(write("no_t.csv", "time,tau,theta_hub\n" + rows), *model); }),
      {"no_t.csv", "no column 't'", "time, tau, theta_hub"});
  test::expect_contains(test::error_of([&] {
                          load_measurement(write("no_u.csv", "t,u,theta_hub\n" + rows), *model);
                        }),
                        {"no_u.csv", "no column 'tau'"});
  std::string gap = "t,tau,theta_hub\n" + rows + "0.5,0,0\n";
  test::expect_contains(test::error_of([&] { load_measurement(write("gap.csv", gap), *model); }),
                        {"gap.csv", "row 102", "uniformly sampled"});
  // A recording without a sensor that measures the hub cannot drive the comparison.
  std::string strain_only = "t,tau,eps_base\n" + rows;
  Measurement m = load_measurement(write("strain.csv", strain_only), *model);
  test::expect_contains(test::error_of([&] { compare_to_measurement(*model, m); }),
                        {"strain.csv", "hub_angle"});
}

TEST(Diagnose, AnActuatorEffectOnTheSecondJointIsFoundThere) {
  // Spong's 2-link arm (horizontal, elastic joints), viscous friction on the second motor only,
  // simulated by flexinv itself from smooth open-loop torques with sensor quantisation. This
  // checks the per-input candidates (the physics oracles are the truth-simulator cases above):
  // the finding must name input tau2 and its coefficient.
  std::string y = read_text_file(test::example("models/spong_2link_horizontal.yaml"));
  const std::string bare = y;
  y += "\neffects: [{type: viscous_friction, input: tau2, b: 0.3}]\n";
  auto truth = load_model_text(y, "<truth>");
  const int N = 2001;
  Vec t = Vec::LinSpaced(N, 0.0, 2.0);
  auto u = [](double s, double* out) {
    out[0] = 0.4 * std::sin(2 * M_PI * 1.3 * s) + 0.2 * std::sin(2 * M_PI * 3.1 * s);
    out[1] = 0.3 * std::sin(2 * M_PI * 1.7 * s + 0.5) + 0.15 * std::sin(2 * M_PI * 4.3 * s);
  };
  SimulationOptions so;
  so.rtol = 1e-10;
  SimulationResult r = simulate(*truth, u, truth->initial_q(), truth->initial_v(), t, so);
  ASSERT_TRUE(r.ok) << r.message;
  const fs::path dir = fs::path(FLEXINV_TRUTH_DIR) / "spong_tau2";
  fs::create_directories(dir);
  std::ofstream csv((dir / "data.csv").string());
  csv.precision(12);
  csv << "t,tau1,tau2,q1,q2,motor1,motor2\n";
  const double quantum = 2 * M_PI / 65536;  // 16-bit encoders
  for (int k = 0; k < N; ++k) {
    double in[2];
    u(t(k), in);
    csv << t(k) << "," << in[0] << "," << in[1];
    for (const char* s : {"q1", "q2", "motor1", "motor2"})
      csv << "," << quantum * std::round(r.y(k, truth->sensor_index(s)) / quantum);
    csv << "\n";
  }
  csv.close();
  auto model = load_model_text(bare, "<bare>");
  Measurement data = load_measurement((dir / "data.csv").string(), *model);
  DiagnoseOptions o;
  Diagnosis d = diagnose(bare, "<bare>", data, o);
  ASSERT_EQ(d.verdict, "viscous_friction") << d.verdict_reason;
  EXPECT_EQ(d.findings.front().target, "tau2");
  EXPECT_NEAR(parameter(d.findings.front(), "b"), 0.3, 0.06);
}
