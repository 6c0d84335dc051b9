// Closed kinematic loops (issue #19): the planar multibody model against closed forms — the
// four-bar's rocker angle, the slider-crank's slider motion and crank torque —, the flexible beam
// against the flexible-link model, energy conservation and the loop constraints (c, C v,
// C a + Ċ v) along simulations, and the errors for loops that cannot close or repeat.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>

#include "model_fixtures.hpp"
#include "problems/errors.hpp"
#include "problems/flexible_link.hpp"
#include "problems/modes.hpp"
#include "problems/multibody.hpp"
#include "solvers/simulation/simulate.hpp"
#include "test_support.hpp"

using namespace flexinv;

namespace {

const PlanarMultibody& multibody(const std::shared_ptr<Model>& m) {
  return dynamic_cast<const PlanarMultibody&>(*m);
}

/// max |c|, |C v| and |C a + Ċ v| at a model state: the last from the loop points'
/// accelerations, and (to 1e-6, the difference quotient's error) with Ċ v by central
/// differences of C along v, an independent check of the same quantity.
std::array<double, 4> loop_violation(const PlanarMultibody& m, const Vec& z, const Vec& zd,
                                     const Vec& zdd) {
  Vec q, v, a;
  m.full_state(z, zd, zdd, q, v, a);
  const double h = 1e-6;
  const Vec Cdot_v =
      (m.constraint_jacobian(q + h * v) * v - m.constraint_jacobian(q - h * v) * v) / (2 * h);
  return {m.constraints(q).cwiseAbs().maxCoeff(),
          (m.constraint_jacobian(q) * v).cwiseAbs().maxCoeff(),
          m.constraint_acceleration(q, v, a).cwiseAbs().maxCoeff(),
          (m.constraint_jacobian(q) * a + Cdot_v).cwiseAbs().maxCoeff()};
}

double wrap(double x) { return std::remainder(x, 2 * M_PI); }

/// det D of the end-effector output (ee_x, ee_y) at coordinates z, D = ∂ÿ/∂u = C_y M⁻¹ B: it
/// depends on z alone.
double decoupling_determinant(const Model& m, const Vec& z) {
  const int ix = m.sensor_index("ee_x");
  const Vec zero = Vec::Zero(m.nq()), u = Vec::Zero(m.nu());
  Mat Ja, Ju, Yq;
  m.residual_jacobians(0.0, z, zero, zero, u, nullptr, nullptr, &Ja, &Ju);
  m.output_jacobians(z, zero, zero, &Yq, nullptr, nullptr);
  return (Yq.middleRows(ix, 2) * Ja.inverse() * (-Ju)).determinant();
}

}  // namespace

TEST(Multibody, FourBarRockerAngleIsTheCircleIntersection) {
  auto model = test::example_model("four_bar");
  const PlanarMultibody& m = multibody(model);
  ASSERT_EQ(m.nq(), 1);
  ASSERT_EQ(m.constraint_count(), 2);
  const double a = 0.1, b = 0.35, c = 0.3, d = 0.3;
  for (double theta = -M_PI; theta < M_PI; theta += 0.25) {
    Vec z(1), zero = Vec::Zero(1);
    z << theta;
    Vec q, v, acc;
    m.full_state(z, zero, zero, q, v, acc);
    // C on the circle of radius c about D and of radius b about B: the intersection on the side
    // of the assembly the model started in (the rocker above the ground line).
    const double Bx = a * std::cos(theta), By = a * std::sin(theta);
    const double ex = d - Bx, ey = -By, e = std::hypot(ex, ey);
    const double along = (b * b - c * c + e * e) / (2 * e),
                 across = std::sqrt(b * b - along * along);
    const double Cx = Bx + (along * ex - across * ey) / e, Cy = By + (along * ey + across * ex) / e;
    const double psi = std::atan2(Cy, Cx - d);
    EXPECT_NEAR(wrap(q(2) - psi), 0.0, 1e-12) << "theta " << theta;
    const double coupler = std::atan2(Cy - By, Cx - Bx);
    EXPECT_NEAR(wrap(q(0) + q(1) - coupler), 0.0, 1e-12) << "theta " << theta;
    EXPECT_LT(m.constraints(q).cwiseAbs().maxCoeff(), 1e-14);
  }
}

TEST(Multibody, SliderCrankMotionAndTorqueAreTheClosedForms) {
  auto model = test::example_model("slider_crank");
  const PlanarMultibody& m = multibody(model);
  const double r = 0.1, l = 0.3, J = 2.0e-3, ms = 1.5;
  for (double theta : {-2.5, -1.0, 0.0, 0.4, 1.3, 2.9}) {
    const double th_d = 3.0, th_dd = -7.0;
    const double sn = std::sin(theta), cs = std::cos(theta), W = std::sqrt(l * l - r * r * sn * sn);
    const double s = r * cs + W;
    const double s1 = -r * sn - r * r * sn * cs / W;
    const double s2 = -r * cs - r * r * std::cos(2 * theta) / W -
                      std::pow(r, 4) * sn * sn * cs * cs / (W * W * W);
    const double sdd = s2 * th_d * th_d + s1 * th_dd;
    Vec z(1), zd(1), zdd(1), u = Vec::Zero(1);
    z << theta;
    zd << th_d;
    zdd << th_dd;
    const Vec y = m.outputs(z, zd, zdd);
    EXPECT_NEAR(y(0), s, 1e-13);
    EXPECT_NEAR(y(1), s1 * th_d, 1e-12);
    EXPECT_NEAR(y(2), sdd, 1e-11);
    // r = τ_needed − u: with u = 0 the residual is the torque the motion needs (the rod's
    // 1e-9 kg is the only difference).
    const double tau = J * th_dd + ms * sdd * s1;
    EXPECT_NEAR(m.residual(0.0, z, zd, zdd, u)(0), tau, 1e-7 * std::max(1.0, std::abs(tau)));
    // The slider's loop force: the rod pushes it with the force its acceleration needs.
    const Vec lam = m.multipliers(0.0, z, zd, zdd, u);
    EXPECT_NEAR(std::abs(lam(0)), std::abs(ms * sdd), 1e-7 * std::max(1.0, std::abs(ms * sdd)));
  }
}

TEST(Multibody, BeamOnARevoluteJointIsTheFlexibleLinkModel) {
  // The same beam and tip mass as a flexible_link (J_hub 0): identical basis, so identical
  // linearised mass and stiffness matrices (the multibody model adds the centrifugal terms the
  // linear flexible link neglects; at rest they vanish).
  const std::string beam = "{E: 70e9, I: 4.0e-11, rho: 0.35, length: 0.8, modes: 3}";
  auto mb = load_model_text(R"(
type: planar_multibody
bodies:
  - {name: link, beam: )" + beam +
                                R"(}
  - {name: tip, mass: 0.12, inertia: 2.0e-5}
joints:
  - {name: theta, type: revolute, parent: ground, child: link, active: true}
  - {name: tipfix, type: fixed, parent: link, at: 0.8, child: tip}
)",
                            "<beam>");
  auto fl = load_model_text(R"(
type: flexible_link
modes: 3
parameters: {E: 70e9, I: 4.0e-11, rho: 0.35, L: 0.8, J_hub: 0, m_tip: 0.12, J_tip: 2.0e-5}
)",
                            "<link>");
  ASSERT_EQ(mb->nq(), fl->nq());
  const Vec q = Vec::Zero(4), v = Vec::Zero(4), a = Vec::Zero(4), u = Vec::Zero(1);
  Mat Kmb, Mmb, Kfl, Mfl;
  mb->residual_jacobians(0, q, v, a, u, &Kmb, nullptr, &Mmb, nullptr);
  fl->residual_jacobians(0, q, v, a, u, &Kfl, nullptr, &Mfl, nullptr);
  EXPECT_LT((Mmb - Mfl).cwiseAbs().maxCoeff(), 1e-10 * Mfl.cwiseAbs().maxCoeff()) << Mmb << "\n\n"
                                                                                  << Mfl;
  EXPECT_LT((Kmb - Kfl).cwiseAbs().maxCoeff(), 1e-10 * Kfl.cwiseAbs().maxCoeff());
}

TEST(Multibody, MassMatrixOverrideEqualsTheResidualsAccelerationJacobian) {
  for (const char* name : {"four_bar", "lambda_model1", "lambda_model2"}) {
    auto m = test::example_model(name);
    Vec z = m->initial_q();
    for (int i = 0; i < m->nq(); ++i) z[i] += m->coordinate_units()[i] == "m" ? 0.003 : 0.2;
    const Vec zero = Vec::Zero(m->nq()), u = Vec::Zero(m->nu());
    Mat Ja;
    m->residual_jacobians(0.0, z, zero, zero, u, nullptr, nullptr, &Ja, nullptr);
    EXPECT_LT((m->mass_matrix(z) - Ja).cwiseAbs().maxCoeff(), 1e-12 * Ja.cwiseAbs().maxCoeff())
        << name;
  }
}

TEST(Multibody, FreeMotionConservesEnergyAndKeepsTheLoopsClosed) {
  for (const char* name : {"four_bar", "slider_crank"}) {
    auto model = test::example_model(name);
    const PlanarMultibody& m = multibody(model);
    const Vec q0 = m.initial_q();
    Vec v0 = Vec::Constant(m.nq(), 4.0);
    Vec t = Vec::LinSpaced(201, 0.0, 2.0);
    InputFunction zero = [](double, double* u) { u[0] = 0.0; };
    SimulationOptions opt;
    opt.rtol = 1e-11;
    opt.atol = 1e-13;
    SimulationResult r = simulate(m, zero, q0, v0, t, opt);
    ASSERT_TRUE(r.ok) << r.message;
    const double E0 = m.kinetic_energy(q0, v0) + m.potential_energy(q0);
    double drift = 0, worst_c = 0, worst_cv = 0, worst_ca = 0, worst_ca_fd = 0;
    for (Eigen::Index k = 0; k < t.size(); ++k) {
      const Vec z = r.q.row(k).transpose(), zd = r.v.row(k).transpose(),
                zdd = r.a.row(k).transpose();
      drift = std::max(drift, std::abs(m.kinetic_energy(z, zd) + m.potential_energy(z) - E0));
      const auto c = loop_violation(m, z, zd, zdd);
      worst_c = std::max(worst_c, c[0]);
      worst_cv = std::max(worst_cv, c[1]);
      worst_ca = std::max(worst_ca, c[2]);
      worst_ca_fd = std::max(worst_ca_fd, c[3]);
    }
    EXPECT_LT(drift, 1e-7 * E0) << name;
    EXPECT_LT(worst_c, 1e-10) << name;
    EXPECT_LT(worst_cv, 1e-10) << name;
    EXPECT_LT(worst_ca, 1e-10) << name;
    EXPECT_LT(worst_ca_fd, 1e-6) << name << " (C a + Ċ v, Ċ v by central differences)";
  }
}

TEST(Multibody, LoopsThatCannotCloseOrRepeatAreReportedByName) {
  const std::string base = R"(
type: planar_multibody
bodies:
  - {name: crank, mass: 0.2, inertia: 1e-4}
  - {name: coupler, mass: 0.5, inertia: 5e-3}
  - {name: rocker, mass: 0.4, inertia: 3e-3}
joints:
  - {name: theta, type: revolute, parent: ground, child: crank, active: true, initial: 0.6}
  - {name: beta, type: revolute, parent: crank, at: [0.1, 0], child: coupler, initial: 0.6}
  - {name: psi, type: revolute, parent: ground, at: [ROCKER, 0], child: rocker, initial: 1.7}
loops:
  - {name: C, a: {body: coupler, at: [0.35, 0]}, b: {body: rocker, at: [0.3, 0]}}
)";
  auto with = [&](const std::string& ground, const std::string& extra) {
    std::string y = base;
    y.replace(y.find("ROCKER"), 6, ground);
    return y + extra;
  };
  // D 2 m away: the coupler and rocker cannot reach.
  std::string msg = test::error_of([&] { load_model_text(with("2.0", ""), "<far>"); });
  EXPECT_NE(msg.find("loop C does not close"), std::string::npos) << msg;
  EXPECT_NE(msg.find("m apart"), std::string::npos) << msg;
  // The same loop twice.
  msg = test::error_of([&] {
    load_model_text(with("0.3",
                         "  - {name: again, a: {body: coupler, at: [0.35, 0]}, b: {body: rocker, "
                         "at: [0.3, 0]}}\n"),
                    "<twice>");
  });
  EXPECT_NE(msg.find("loop again is redundant"), std::string::npos) << msg;
  msg = test::error_of([&] {
    load_model_text(
        with("0.3", "").replace(with("0.3", "").find("{body: rocker"), 13, "{body: nobody"),
        "<unknown>");
  });
  EXPECT_NE(msg.find("no body of that name"), std::string::npos) << msg;
}

namespace {

// Seed 000, Table 1: the long link's frequencies [Hz] of model-1 and model-2.
const double kTable1Model1[] = {2.49, 20.42, 37.48, 71.18, 110.7, 145.8};
const double kTable1Model2[] = {2.46, 20.30, 37.23, 70.81, 110.4, 145.5};
// The documented residual differences of the beam model (docs/models.md, The lambda robot).
constexpr double kTable1Tolerance = 0.017;

std::vector<int> drives(const Model& m) {
  std::vector<int> held;
  for (const char* c : {"s1", "s2"})
    held.push_back(static_cast<int>(std::find(m.coordinates().begin(), m.coordinates().end(), c) -
                                    m.coordinates().begin()));
  return held;
}

std::string cli(const std::string& args) {
  std::string out;
  FILE* p = popen((std::string(FLEXINV_BINARY) + " " + args + " 2>&1").c_str(), "r");
  std::array<char, 4096> buf;
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) out.append(buf.data(), n);
  EXPECT_EQ(pclose(p), 0) << out;
  return out;
}

}  // namespace

TEST(Multibody, LambdaRobotWithTheDrivesHeldReproducesSeed000Table1) {
  // With the drives held the long link is pinned at carriage 2 and held transversely at the loop
  // joint by the (rigid, or stiff-axially) short link: its frequencies are those of its basis
  // problem — exactly for model-1 — and Table 1's within the documented differences.
  auto m1 = test::example_model("lambda_model1");
  const PlanarMultibody& mb1 = multibody(m1);
  const auto modes1 = modal_analysis(*m1, m1->initial_q(), drives(*m1));
  ASSERT_EQ(modes1.size(), 6u);
  const Vec& w = mb1.beam_omega(3);  // body 3: the long link
  for (int i = 0; i < 6; ++i) {
    EXPECT_NEAR(modes1[i].freq_hz, w(i) / (2 * M_PI), 1e-6 * modes1[i].freq_hz) << "mode " << i;
    EXPECT_NEAR(modes1[i].freq_hz / kTable1Model1[i], 1.0, kTable1Tolerance) << "mode " << i;
    EXPECT_NEAR(modes1[i].damping_ratio, 0.01, 1e-6) << "mode " << i;
  }
  auto m2 = test::example_model("lambda_model2");
  const PlanarMultibody& mb2 = multibody(m2);
  for (int i = 0; i < 6; ++i)
    EXPECT_NEAR(mb2.beam_omega(3)(i) / (2 * M_PI) / kTable1Model2[i], 1.0, kTable1Tolerance);
  EXPECT_NEAR(mb2.beam_omega(2)(0) / (2 * M_PI), 14.0, 0.05);  // the short link: "about 14 Hz"
  // model-2's link is softer in every mode, as in the paper.
  for (int i = 0; i < 6; ++i) EXPECT_LT(mb2.beam_omega(3)(i), w(i));
  // The same through the command line.
  const std::string out =
      cli("modes " + test::example("models/lambda_model1.yaml") + " --hold s1,s2 --json");
  const auto j = nlohmann::json::parse(out);
  ASSERT_EQ(j["modes"].size(), 6u);
  EXPECT_NEAR(j["modes"][0]["frequency_hz"].get<double>(), modes1[0].freq_hz, 1e-9);
  EXPECT_EQ(j["links"][0]["body"], "long");
}

TEST(Multibody, LambdaRobotRigidInversionOfSeed000PathsReplaysWithTheLoopClosed) {
  for (const char* path :
       {"{type: line, start: [0.5, 0.8660], end: [0.8, 0.7660], max_speed: 1.24, accel_time: "
        "0.15}",
        "{type: figure_eight, center: [0.5, 0.8660], a: 0.12, max_speed: 1.02, accel_time: "
        "0.2}"}) {
    for (const char* model : {"lambda_model1", "lambda_model2"}) {
      const Request req = test::request_text(
          std::string("model: ../models/") + model +
          ".yaml\nmethod: rigid\noutput: [ee_x, ee_y]\npath: " + path + "\nsample_rate: 1000\n");
      const InversionResult r = invert(req);
      ASSERT_TRUE(r.summary.usable()) << model << " " << path << ": " << r.summary.message;
      EXPECT_LT(r.summary.replay_error_max, 1e-8) << model << " " << path;
      EXPECT_LT(r.summary.extra.at("loop_closure_max"), 1e-10) << model << " " << path;
      EXPECT_LT(r.summary.extra.at("loop_velocity_max"), 1e-10) << model << " " << path;
    }
  }
}

TEST(Multibody, LambdaRobotEndEffectorIsNonMinimumPhaseForDae) {
  const Request req = test::request_text(
      "model: ../models/lambda_model1.yaml\nmethod: dae\noutput: [ee_x, ee_y]\n"
      "path: {type: line, start: [0.5, 0.8660], end: [0.8, 0.7660], max_speed: 1.24}\n"
      "sample_rate: 1000\n");
  test::expect_contains(test::inversion_error<InfeasibleError>(req),
                        {"non-minimum phase", "unstable eigenvalues", "use method: bvp"});
}

TEST(Multibody, DeflectionScaledOutputIsBetweenTheRigidMechanismAndTheRealPoint) {
  // Seed 001's λ-output: the end-effector of the mechanism with every deflection scaled by λ.
  // λ = 1 is the point itself; λ = 0 the point of the rigid mechanism (η = 0, loops closed
  // again); at 0.7 it is the point computed with 0.7 η.
  auto m = test::example_model("lambda_model1");
  const int x = m->sensor_index("ee_x"), xl = m->sensor_index("ee_x_07"),
            yl = m->sensor_index("ee_y_07");
  ASSERT_GE(xl, 0);
  Vec z = m->initial_q(), zl = z, zero = Vec::Zero(m->nq());
  for (int i = 2; i < m->nq(); ++i) z[i] = 0.01 / i;  // the modes deflected
  for (int i = 2; i < m->nq(); ++i) zl[i] = 0.7 * z[i];
  const Vec y = m->outputs(z, zero, zero), y_at = m->outputs(zl, zero, zero);
  EXPECT_NEAR(y(xl), y_at(x), 1e-14);
  EXPECT_NEAR(y(yl), y_at(x + 1), 1e-14);
  EXPECT_GT(std::abs(y(xl) - y(x)), 1e-3);  // it is not the real point
}

TEST(Multibody, LambdaRobotBvpTracksTheEndEffectorWithTheLoopClosed) {
  // seed 000's line at 0.3 of its size and a figure-eight (a = 0.04 m): non-minimum phase, the
  // drives move before the end-effector does, and the replay follows the path.
  for (const char* file : {"requests/lambda_line_bvp.yaml", "requests/lambda_eight_bvp.yaml"}) {
    SCOPED_TRACE(file);
    const Request req = load_request_file(test::example(file));
    const InversionResult r = invert(req);
    ASSERT_TRUE(r.summary.usable()) << r.summary.message;
    EXPECT_LT(r.summary.replay_error_max, 1e-5);
    EXPECT_LT(r.summary.extra.at("loop_closure_max"), 1e-10);
    EXPECT_LT(r.summary.extra.at("loop_velocity_max"), 1e-10);
    EXPECT_EQ(r.summary.extra.at("unstable_zeros"), 3.0);
    const Trajectory& tr = r.trajectory;
    double before = 0;  // drive force before the end-effector starts
    for (Eigen::Index k = 0; k < tr.samples() && tr.t(k) < -0.01; ++k)
      before = std::max(before, tr.u.row(k).cwiseAbs().maxCoeff());
    EXPECT_GT(before, 0.1);
  }
}

TEST(Multibody, LambdaRobotOptimalInvertsSeed000FullPathsWithTheLoopClosed) {
  // The whole line (1.24 m/s) and figure-eight (1.02 m/s), beyond bvp's reach: along either the
  // end-effector's decoupling matrix changes sign with the deflection (its relative degree does
  // not hold: LambdaEndEffectorDecouplingChangesSignWithTheDeflection). optimal needs no relative
  // degree: the end-effector stays on the path, the replay follows it, the loop stays closed, and
  // the drives move before the end-effector does.
  for (const char* file :
       {"requests/lambda_line_optimal.yaml", "requests/lambda_eight_optimal.yaml"}) {
    SCOPED_TRACE(file);
    const Request req = load_request_file(test::example(file));
    const InversionResult r = invert(req);
    ASSERT_TRUE(r.summary.usable()) << r.summary.message;
    EXPECT_LT(r.summary.path_error_max, 1e-6);
    EXPECT_LT(r.summary.replay_error_max, 1e-5);
    EXPECT_LT(r.summary.extra.at("loop_closure_max"), 1e-10);
    EXPECT_LT(r.summary.extra.at("loop_velocity_max"), 1e-10);
    const Trajectory& tr = r.trajectory;
    double lo = INFINITY, hi = -INFINITY;
    for (Eigen::Index k = 0; k < tr.samples(); k += 5) {
      const double d = decoupling_determinant(*req.model, tr.q.row(k).transpose());
      lo = std::min(lo, d), hi = std::max(hi, d);
    }
    EXPECT_LT(lo, 0.0);
    EXPECT_GT(hi, 0.0);
    double before = 0;
    for (Eigen::Index k = 0; k < tr.samples() && tr.t(k) < -0.01; ++k)
      before = std::max(before, tr.u.row(k).cwiseAbs().maxCoeff());
    EXPECT_GT(before, 0.1);
  }
}

TEST(Multibody, Seed000StoryModel1InputsIntoModel2VersusModel2Inputs) {
  // `flexinv compare --plant lambda_model2.yaml`: bvp's feedforward from model-1 played into
  // model-2 (the "real robot") versus bvp's from model-2 itself: the maximum tracking error and
  // the oscillation after the path fall (the paper: 55 % and 66.7 % on the real robot, with
  // feedback); rigid inversion knows no flexibility, so it gains nothing.
  const std::string out = cli("compare " + test::example("requests/lambda_line_bvp.yaml") +
                              " --methods rigid,bvp --settle 0 --json --plant " +
                              test::example("models/lambda_model2.yaml"));
  const auto j = nlohmann::json::parse(out.substr(out.find('{')));
  ASSERT_EQ(j["methods"].size(), 2u);
  const auto& rigid = j["methods"][0];
  const auto& bvp = j["methods"][1];
  ASSERT_EQ(bvp["status"], "ok") << out;
  EXPECT_GT(bvp["plant_model_inverse"]["tracking_error_max_reduction"].get<double>(), 0.9);
  EXPECT_GT(bvp["plant_model_inverse"]["residual_vibration_reduction"].get<double>(), 0.9);
  EXPECT_LT(bvp["plant_model_inverse"]["tracking_error_max"].get<double>(), 1e-4);
  EXPECT_LT(std::abs(rigid["plant_model_inverse"]["tracking_error_max_reduction"].get<double>()),
            0.1);
  // model-1's flexible inverse is still far better on model-2 than the rigid one.
  EXPECT_LT(bvp["tracking_error_max"].get<double>(),
            0.1 * rigid["tracking_error_max"].get<double>());
}

TEST(Multibody, LambdaEndEffectorDecouplingChangesSignWithTheDeflection) {
  // Why bvp stops at about 0.3 of seed 000's full line (docs/requests.md, Which motions are
  // invertible): D = ∂ÿ_ee/∂u = C_y M⁻¹ B is nearly singular at rest and its determinant changes
  // sign with about 1 cm of the first mode's deflection (the full line deflects it ~4 cm).
  auto m = test::example_model("lambda_model1");
  auto det_D = [&](double eta1) {
    Vec z = m->initial_q();
    z[2] += eta1;  // long_eta1
    return decoupling_determinant(*m, z);
  };
  ASSERT_EQ(m->coordinates()[2], "long_eta1");
  EXPECT_LT(det_D(0.0), 0.0);
  EXPECT_LT(det_D(-0.02), 0.0);
  EXPECT_GT(det_D(0.02), 0.0);  // changed sign between 0 and 2 cm
}

TEST(Multibody, LambdaRobotSimulationKeepsTheLoopClosed) {
  // Both beams flexible (model-2), the drives pushed: c, C v and C a + Ċ v along the run.
  auto model = test::example_model("lambda_model2");
  const PlanarMultibody& m = multibody(model);
  Vec v0 = Vec::Zero(m.nq());
  v0[0] = 0.3;
  Vec t = Vec::LinSpaced(101, 0.0, 0.5);
  InputFunction push = [](double t, double* u) {
    u[0] = 20 * std::sin(8 * t);
    u[1] = -10 * std::sin(5 * t);
  };
  SimulationResult r = simulate(m, push, m.initial_q(), v0, t, {});
  ASSERT_TRUE(r.ok) << r.message;
  double worst = 0;
  for (Eigen::Index k = 0; k < t.size(); ++k) {
    const auto c =
        loop_violation(m, r.q.row(k).transpose(), r.v.row(k).transpose(), r.a.row(k).transpose());
    worst = std::max({worst, c[0], c[1], c[2]});
  }
  EXPECT_LT(worst, 1e-10);
  // The drives moved the mechanism well away from its start.
  EXPECT_GT((r.q.row(t.size() - 1) - r.q.row(0)).head(2).cwiseAbs().maxCoeff(), 0.02);
}
