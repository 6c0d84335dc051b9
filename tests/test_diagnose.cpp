// The diagnosis on lab-like recordings with a hidden effect, made by an independent truth
// simulator (tests/truth/flexlink_truth.py: 40-element beam, 8 modes, closed-loop PD hub at
// 1 kHz, sensor noise and quantisation, Karnopp stick-slip): for each effect identifier the
// verdict names it and the channel that carries the evidence, the fitted parameters are within
// 20 % of the truth, and the model file written by --apply scores at least 50 % better. Judged on
// families: recordings without a hidden effect (several seeds and noise levels) give "none"
// in every one; the effects of issue #15 (a viscous friction seen in one channel only, a mode
// that one chirp burst excites, an actuator constant and a sensor gain, a softer and damped link)
// on two noise seeds; two hidden effects are found in two rounds and bring the score within
// 10 % of the true model's.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <set>

#include "problems/effects.hpp"
#include "problems/model_io.hpp"
#include "problems/text.hpp"
#include "problems/yaml_field.hpp"
#include "solvers/identification/diagnose.hpp"
#include "solvers/simulation/simulate.hpp"
#include "test_support.hpp"
#include "truth_recording.hpp"

using namespace flexinv;
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

using flexinv::truth::recording;

json read_json(const std::string& path) {
  std::ifstream in(path);
  return json::parse(in);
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

Round diagnose_round(const std::string& dir, const std::string& model_file, const std::string& out,
                     double must_fall_to = 0.5) {
  auto model = load_model_file(model_file);
  Measurement data = load_measurement(dir + "/data.csv", *model);
  DiagnoseOptions o;
  Round r{diagnose(read_text_file(model_file), model_file, data, o), ""};
  if (r.d.verdict != "none") {
    EXPECT_FALSE(r.d.evidence_channels.empty());
    EXPECT_TRUE(r.d.findings.front().cross_validated);
    r.applied = dir + "/" + out;
    std::ofstream(r.applied) << r.d.findings.front().model_yaml;
    // Apply = the written file: it validates and scores as the diagnosis said, and it lowers the
    // score to `must_fall_to` of the baseline's at least (half, with one hidden effect).
    auto applied = load_model_file(r.applied);
    const double after = validate(*applied, data, ValidateOptions{}).score;
    EXPECT_NEAR(after, r.d.findings.front().score_fit, 1e-6 * after);  // two- vs one-pass variance
    EXPECT_LE(after, must_fall_to * r.d.baseline.score)
        << r.d.verdict << ": score " << r.d.baseline.score << " -> " << after;
  }
  return r;
}

/// The flexinv model of a recording with the truth's hidden effects and parameters: what the
/// diagnosis should end at.
std::shared_ptr<const Model> true_model(const std::string& dir) {
  const json truth = read_json(dir + "/truth.json");
  auto nominal = load_model_file(dir + "/model.yaml");
  std::vector<std::pair<std::string, double>> set;
  std::vector<EffectSpec> add;
  for (const json& e : truth["effects"]) {
    const std::string type = e["effect"];
    if (type.rfind("parameter:", 0) == 0) {
      for (const auto& [k, v] : e["parameters"].items()) set.emplace_back(k, v.get<double>());
      continue;
    }
    EffectSpec spec{type, "", "", {}, {}};
    for (const auto& [k, v] : e["parameters"].items()) {
      if (k == "sensor")
        spec.sensor = v.get<std::string>();
      else if (k == "gains")
        for (const auto& [g, x] : v.items()) spec.gains.emplace_back(g, x.get<double>());
      else
        spec.parameters.emplace_back(k, v.get<double>());
    }
    add.push_back(spec);
  }
  std::shared_ptr<Model> bare = bare_model(*nominal).with_parameters(set);
  check_effects(add, *bare);
  return with_effects(bare, add);
}

struct Case {
  std::string scenario, effect;
  /// (truth parameter, fitted parameter): the truth value is divided by `divide_by` (for
  /// motor_electrical only k_t/R is observable, the fit holds R = 1).
  std::vector<std::pair<std::string, std::string>> checks;
  std::string divide_by;
  std::string channel = "";  ///< a channel that must carry the evidence
  int seed = 1;
  bool again = true;  ///< diagnose the applied model once more (it must say none)
};

void PrintTo(const Case& c, std::ostream* os) { *os << c.scenario; }

class HiddenEffect : public ::testing::TestWithParam<Case> {};

}  // namespace

TEST_P(HiddenEffect, IsNamedFittedAndApplied) {
  const Case& c = GetParam();
  const std::string dir = recording(c.scenario, c.seed);
  const json truth = read_json(dir + "/truth.json");
  Round r = diagnose_round(dir, dir + "/model.yaml", "applied.yaml");
  const Diagnosis& d = r.d;
  ASSERT_EQ(d.verdict, c.effect) << d.verdict_reason;
  if (!c.channel.empty())
    EXPECT_NE(std::find(d.evidence_channels.begin(), d.evidence_channels.end(), c.channel),
              d.evidence_channels.end())
        << d.verdict_reason;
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
  if (c.effect == "sensor_offset" || c.effect == "sensor_gain")
    EXPECT_EQ(top.target, tp["sensor"].get<std::string>());
  // The applied model: diagnosing it again finds nothing more.
  if (!c.again) return;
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
        Case{"backlash", "backlash", {{"width", "width"}, {"J_motor", "J_motor"}}, ""},
        // Issue #15: evidence in one channel only, an excitation window, new candidates; each
        // on two noise seeds.
        Case{"viscous_small", "viscous_friction", {{"b", "b"}}, "", "torque_theta"},
        Case{"viscous_small", "viscous_friction", {{"b", "b"}}, "", "torque_theta", 2, false},
        Case{"extra_mode_burst",
             "extra_mode",
             {{"frequency", "frequency"}, {"gains.eps_base", "gain:eps_base"}},
             "",
             "eps_base"},
        Case{"extra_mode_burst",
             "extra_mode",
             {{"frequency", "frequency"}, {"gains.eps_base", "gain:eps_base"}},
             "",
             "eps_base",
             2,
             false},
        Case{"input_gain", "input_gain", {{"gain", "gain"}}, "", "torque_theta"},
        Case{"input_gain", "input_gain", {{"gain", "gain"}}, "", "torque_theta", 2, false},
        Case{"sensor_gain", "sensor_gain", {{"gain", "gain"}}, "", "eps_mid"},
        Case{"sensor_gain", "sensor_gain", {{"gain", "gain"}}, "", "eps_mid", 2, false}),
    [](const ::testing::TestParamInfo<Case>& i) {
      return i.param.scenario + (i.param.seed != 1 ? "_seed" + std::to_string(i.param.seed) : "");
    });

struct Null {
  std::string scenario;
  int seed;
  double noise_scale;
};
void PrintTo(const Null& c, std::ostream* os) { *os << c.scenario << " " << c.seed; }

class NoHiddenEffect : public ::testing::TestWithParam<Null> {};

TEST_P(NoHiddenEffect, VerdictIsNone) {
  const Null& c = GetParam();
  // 12 s records for the family (the effects above use 20 s): the rule must hold on short ones.
  const std::string dir = recording(c.scenario, c.seed, c.noise_scale, c.seed == 1 ? 20.0 : 12.0);
  Round r = diagnose_round(dir, dir + "/model.yaml", "applied.yaml");
  EXPECT_EQ(r.d.verdict, "none") << r.d.verdict_reason;
  // noise only: the model explains the recording (to the noise, which grows with its scale)
  EXPECT_LT(r.d.baseline.score, 0.05 * std::max(1.0, c.noise_scale));
}

// Ten recordings without a hidden effect: two references, five seeds, noise from 0.5x to 4x.
INSTANTIATE_TEST_SUITE_P(
    Diagnose, NoHiddenEffect,
    ::testing::Values(Null{"none_steps", 1, 1.0}, Null{"none_multisine", 1, 1.0},
                      Null{"none_steps", 2, 0.5}, Null{"none_steps", 3, 2.0},
                      Null{"none_steps", 4, 4.0}, Null{"none_steps", 5, 1.0},
                      Null{"none_multisine", 2, 0.5}, Null{"none_multisine", 3, 2.0},
                      Null{"none_multisine", 4, 1.0}, Null{"none_multisine", 5, 4.0}),
    [](const ::testing::TestParamInfo<Null>& i) {
      return i.param.scenario + "_seed" + std::to_string(i.param.seed);
    });

struct Two {
  std::string scenario;
  std::set<std::string> effects;
  bool third = false;  ///< a third round must say none
};
void PrintTo(const Two& c, std::ostream* os) { *os << c.scenario; }

class TwoHiddenEffects : public ::testing::TestWithParam<Two> {};

TEST_P(TwoHiddenEffects, AreFoundInTwoRoundsAndReachTheTrueModel) {
  const Two& c = GetParam();
  const std::string dir = recording(c.scenario);
  // With a second effect left, the first round's model need not halve the score.
  Round first = diagnose_round(dir, dir + "/model.yaml", "round1.yaml", 0.9);
  ASSERT_FALSE(first.applied.empty()) << first.d.verdict_reason;
  Round second = diagnose_round(dir, first.applied, "round2.yaml", 0.9);
  EXPECT_EQ((std::set<std::string>{first.d.verdict, second.d.verdict}), c.effects)
      << first.d.verdict << ", then " << second.d.verdict << ": " << second.d.verdict_reason;
  ASSERT_FALSE(second.applied.empty());
  // Both applied: within 10 % of the score of the model with the true effects and parameters.
  auto model = load_model_file(second.applied);
  Measurement data = load_measurement(dir + "/data.csv", *model);
  const double applied = validate(*model, data, ValidateOptions{}).score;
  const double truth = validate(*true_model(dir), data, ValidateOptions{}).score;
  EXPECT_LE(applied, 1.1 * truth) << "applied " << applied << ", true model " << truth;
  if (!c.third) return;
  Round third = diagnose_round(dir, second.applied, "round3.yaml");
  EXPECT_EQ(third.d.verdict, "none") << third.d.verdict_reason;
}

INSTANTIATE_TEST_SUITE_P(
    Diagnose, TwoHiddenEffects,
    ::testing::Values(Two{"two_effects", {"coulomb_friction", "extra_mode"}, true},
                      Two{"friction_and_stiffness", {"coulomb_friction", "parameter:E"}},
                      Two{"viscous_and_delay", {"viscous_friction", "input_delay"}}),
    [](const ::testing::TestParamInfo<Two>& i) { return i.param.scenario; });

TEST(Diagnose, ASofterDampedLinkIsFoundSofterAndMoreDamped) {
  // The rig's case: the link's first mode lower than the nominal model's and damped where the
  // nominal model has none (zeta = 0 in the model file), closed loop.
  const std::string dir = recording("softer_damped");
  const json truth = read_json(dir + "/truth.json");
  const double E0 = truth["nominal_params"]["E"], E = truth["truth_params"]["E"];
  Round first = diagnose_round(dir, dir + "/model.yaml", "round1.yaml");
  ASSERT_EQ(first.d.verdict.rfind("parameter:", 0), 0u) << first.d.verdict_reason;
  Round second = diagnose_round(dir, first.applied, "round2.yaml");
  auto model = load_model_file(second.applied.empty() ? first.applied : second.applied);
  double fitted_E = 0, fitted_zeta = 0;
  for (const ModelParameter& p : model->parameters()) {
    if (p.name == "E") fitted_E = p.value;
    if (p.name == "zeta") fitted_zeta = p.value;
  }
  EXPECT_LT(fitted_E, E0);  // softer, not stiffer
  EXPECT_NEAR(fitted_E, E, 0.2 * E);
  EXPECT_GT(fitted_zeta, 0.02);  // damped
}

// The candidates are screened in parallel (DiagnoseOptions::threads): the diagnosis is the same,
// to the bit, on one thread and on three — findings in the same order with the same parameters,
// scores, evaluations and model files (8 s of a recording with hidden Coulomb friction).
TEST(Diagnose, IsTheSameOnOneThreadAndOnSeveral) {
  const std::string dir = recording("coulomb_friction");
  const std::string text = read_text_file(dir + "/model.yaml");
  auto model = load_model_text(text, dir + "/model.yaml");
  const Measurement data = time_window(load_measurement(dir + "/data.csv", *model), 0, 8);
  std::vector<Diagnosis> d;
  for (int threads : {1, 3}) {
    DiagnoseOptions o;
    o.threads = threads;
    d.push_back(diagnose(text, dir + "/model.yaml", data, o));
  }
  EXPECT_EQ(d[0].verdict, d[1].verdict);
  ASSERT_EQ(d[0].findings.size(), d[1].findings.size());
  ASSERT_GT(d[0].findings.size(), 5u);
  for (size_t i = 0; i < d[0].findings.size(); ++i) {
    const Finding &a = d[0].findings[i], &b = d[1].findings[i];
    EXPECT_EQ(a.effect + a.target, b.effect + b.target) << i;
    EXPECT_EQ(a.parameters, b.parameters) << a.effect;
    EXPECT_EQ(a.score_fit, b.score_fit) << a.effect;
    EXPECT_EQ(a.score_after, b.score_after) << a.effect;
    EXPECT_EQ(a.evaluations, b.evaluations) << a.effect;
    EXPECT_EQ(a.model_yaml, b.model_yaml) << a.effect;
  }
  ASSERT_EQ(d[0].after.size(), d[1].after.size());
  for (size_t i = 0; i < d[0].after.size(); ++i)
    EXPECT_EQ(d[0].after[i].first, d[1].after[i].first);
}

TEST(Diagnose, DataErrorsNameTheFileColumnAndRow) {
  auto model = load_model_file(test::example("models/temsrad_arm.yaml"));
  const fs::path dir = fs::path(FLEXINV_TRUTH_DIR) / "bad";
  fs::create_directories(dir);
  auto write = [&](const std::string& name, const std::string& text) {
    std::ofstream((dir / name).string()) << text;
    return (dir / name).string();
  };
  std::string rows, dead;
  for (int i = 0; i < 100; ++i) {
    rows += std::to_string(0.001 * i) + ",0," + std::to_string(1e-3 * std::sin(0.1 * i)) + "\n";
    dead += std::to_string(0.001 * i) + ",0,0.25\n";
  }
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
  // numpy.savetxt's default header ("# t,...") is a comment line: the error says so.
  test::expect_contains(
      test::error_of(
          [&] { load_measurement(write("hash.csv", "# t,tau,theta_hub\n" + rows), *model); }),
      {"hash.csv", "no column 't'", "line 1 names it but starts with '#'", "comments=''"});
  // --from/--to: a window of the record, or an error naming it.
  Measurement whole = load_measurement(write("ok.csv", "t,tau,theta_hub\n" + rows), *model);
  Measurement part = time_window(whole, 0.01, 0.08);
  EXPECT_EQ(part.t.size(), 71);
  EXPECT_DOUBLE_EQ(part.t(0), 0.01);
  test::expect_contains(test::error_of([&] { time_window(whole, 0.05, 0.09); }),
                        {"ok.csv", "the window 0.05 .. 0.09 s holds 41 samples", "at least 64"});
  test::expect_contains(test::error_of([&] { time_window(whole, 0.09, 0.01); }),
                        {"--from 0.09 s must be before --to 0.01 s"});
  // A sensor that never changes (dead, disconnected) is refused, not "explained" by an effect.
  test::expect_contains(test::error_of([&] {
                          load_measurement(write("dead.csv", "t,tau,theta_hub\n" + dead), *model);
                        }),
                        {"dead.csv", "column 'theta_hub' is constant (0.25 in all 100 rows)",
                         "dead or disconnected"});
  // A logger's time in milliseconds: 1 Hz against the model's 4.9 Hz first mode.
  std::string ms;
  for (int i = 0; i < 100; ++i)
    ms += std::to_string(i) + ",0," + std::to_string(1e-3 * std::sin(0.1 * i)) + "\n";
  test::expect_contains(
      test::error_of([&] { load_measurement(write("ms.csv", "t,tau,theta_hub\n" + ms), *model); }),
      {"ms.csv: sampled at 1 Hz (a step of 1 s), below twice the model's lowest mode",
       "is column t in seconds?"});
  // A column named as a sensor but for its case is meant for it: said so, not left out.
  test::expect_contains(
      test::error_of(
          [&] { load_measurement(write("case.csv", "t,tau,Theta_Hub\n" + rows), *model); }),
      {"case.csv", "column 'Theta_Hub' differs from the model's 'theta_hub' only in case"});
  test::expect_contains(
      test::error_of([&] { load_measurement(write("none.csv", "t,tau,angle\n" + rows), *model); }),
      {"none.csv", "none of the model's sensors (theta_hub, dtheta_hub,",
       "columns present: t, tau, angle"});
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

TEST(Diagnose, ATwoLinkFlexibleArmWithBaseStrainGaugesValidatesAndIsDiagnosed) {
  // Two flexible links (examples/models/flexible_2link.yaml's beams), base strain gauges on both,
  // 16-bit joint encoders and gauge noise; simulated by flexinv with 6 modes per link (the truth)
  // and compared with 2-mode models. The model of the right beams explains the strain; a model
  // whose second link is 30 % stiffer than the truth is diagnosed as such (the links' E, ρ, ζ are
  // candidates of arm models).
  auto arm = [](int modes, double E2) {
    return "name: two-flex\ntype: serial_arm\ngravity: 0\nlinks:\n"
           "  - {length: 0.5, flexible: {E: 70e9, I: 1.333e-11, rho: 0.108, modes: " +
           std::to_string(modes) +
           ", zeta: 0.01, h: 0.002}}\n"
           "  - {length: 0.5, flexible: {E: " +
           num_text(E2) + ", I: 1.333e-11, rho: 0.108, modes: " + std::to_string(modes) +
           ", zeta: 0.01, h: 0.002}}\n"
           "joints:\n  - {type: rigid, motor_inertia: 5e-6, gear_ratio: 50}\n"
           "  - {type: rigid, motor_inertia: 5e-6, gear_ratio: 50, mass: 0.3}\n"
           "payload: {mass: 0.1}\ninputs: [tau1, tau2]\nsensors:\n"
           "  - {name: q1, kind: joint_angle, joint: 1}\n  - {name: q2, kind: joint_angle, joint: "
           "2}\n"
           "  - {name: eps1, kind: strain, link: 1, x: 0.01}\n"
           "  - {name: eps2, kind: strain, link: 2, x: 0.01}\n";
  };
  auto truth = load_model_text(arm(6, 70e9), "<truth>");
  const int N = 3001;
  Vec t = Vec::LinSpaced(N, 0.0, 3.0);
  auto u = [](double s, double* out) {  // smooth multisines, 0.4-9 Hz
    out[0] = 0.004 * (std::sin(2 * M_PI * 0.7 * s) + 0.5 * std::sin(2 * M_PI * 3.1 * s + 1) +
                      0.3 * std::sin(2 * M_PI * 8.9 * s));
    out[1] = 0.002 * (std::sin(2 * M_PI * 1.1 * s + 0.5) + 0.5 * std::sin(2 * M_PI * 4.3 * s) +
                      0.3 * std::sin(2 * M_PI * 7.7 * s + 2));
  };
  SimulationOptions so;
  so.rtol = 1e-9;
  SimulationResult r = simulate(*truth, u, truth->initial_q(), truth->initial_v(), t, so);
  ASSERT_TRUE(r.ok) << r.message;
  const fs::path dir = fs::path(FLEXINV_TRUTH_DIR) / "two_flexible_links";
  fs::create_directories(dir);
  std::ofstream csv((dir / "data.csv").string());
  csv.precision(12);
  csv << "t,tau1,tau2,q1,q2,eps1,eps2\n";
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, 2e-7);
  const double quantum = 2 * M_PI / 65536;
  for (int k = 0; k < N; ++k) {
    double in[2];
    u(t(k), in);
    csv << t(k) << "," << in[0] << "," << in[1];
    for (const char* s : {"q1", "q2"})
      csv << "," << quantum * std::round(r.y(k, truth->sensor_index(s)) / quantum);
    for (const char* s : {"eps1", "eps2"})
      csv << "," << r.y(k, truth->sensor_index(s)) + noise(rng);
    csv << "\n";
  }
  csv.close();
  // The right beams with 3 modes: the base strain is explained (and not ~0).
  const std::string right = arm(2, 70e9);
  auto model = load_model_text(right, "<right>");
  Measurement data = load_measurement((dir / "data.csv").string(), *model);
  Validation v = validate(*model, data, ValidateOptions{});
  for (const ChannelReport& ch : v.channels)
    if (ch.name == "eps1" || ch.name == "eps2") EXPECT_LT(ch.error.nrmse, 0.1) << ch.name;
  // A second link 30 % too stiff.
  const std::string stiff = arm(2, 1.3 * 70e9);
  Diagnosis d = diagnose(stiff, "<stiff>", data, DiagnoseOptions{});
  ASSERT_EQ(d.verdict.rfind("parameter:links[1].E", 0), 0u) << d.verdict_reason;
  EXPECT_NEAR(parameter(d.findings.front(), "links[1].E"), 70e9, 0.1 * 70e9);
}
