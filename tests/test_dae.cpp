// Servo-constraint inversion (`method: dae`): closed-form inverses, exact Jacobians of the servo
// constraints, replay of every inversion by forward simulation, the zero dynamics, and the
// failures that must be reported (non-minimum phase, out of reach, path too rough). Plus the
// rigid-vs-flexible comparison.
#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <map>

#include <random>
#include "model_fixtures.hpp"
#include "problems/errors.hpp"
#include "problems/flexible_link.hpp"
#include "problems/request.hpp"
#include "problems/yaml_field.hpp"
#include "solvers/inversion/compare.hpp"
#include "solvers/inversion/invert.hpp"
#include "solvers/inversion/servo_inverse.hpp"
#include "solvers/numerics/small_lu.hpp"
#include "test_support.hpp"

using namespace flexinv;

using test::expect_contains;
using test::inversion_error;
using test::request_text;

namespace {

const char* kChain = R"(
model:
  name: chain3
  type: spring_chain
  masses: [1.0, 2.0, 0.5]
  springs: [100.0, 40.0]
  dampers: [DAMP, DAMP]
  inputs: [F]
  sensors:
    - {name: p3, kind: position, mass: 3}
method: dae
output: p3
path: {type: rest_to_rest, start: [0.0], end: [1.0], duration: 3.0, order: 13}
pre_actuation: 0.2
post_actuation: 1.0
sample_rate: 500
)";

// compare() on a shipped request.
Comparison compare_example(const std::string& request_file, std::vector<std::string> methods,
                           double settle, double pre_post = -1) {
  Request req = load_request_file(test::example(request_file));
  if (pre_post >= 0) req.pre_actuation = req.post_actuation = pre_post;
  CompareOptions opt;
  opt.methods = std::move(methods);
  opt.settle = settle;
  return compare(req, opt);
}

std::string chain(double damping) {
  std::string s = kChain;
  for (size_t p; (p = s.find("DAMP")) != std::string::npos;)
    s.replace(p, 4, std::to_string(damping));
  return s;
}

}  // namespace

// The undamped chain is flat: every position and the force follow from y = x3 and its
// derivatives up to order 6 by walking the chain backwards (m3 ẍ3 = k2 (x2 − x3), ...).
TEST(Dae, SpringChainMatchesTheClosedFormInverse) {
  Request req = request_text(chain(0.0));
  InversionResult r = invert(req);
  ASSERT_TRUE(r.summary.usable()) << r.summary.message;
  EXPECT_EQ(r.summary.extra.at("relative_degree"), 6);
  EXPECT_EQ(r.summary.extra.at("internal_dynamics_dim"), 0);
  EXPECT_EQ(r.summary.extra.at("servo_affine"), 1.0);  // linear: the closed form checks it
  const double m1 = 1, m2 = 2, m3 = 0.5, k1 = 100, k2 = 40;
  double err_u = 0, err_q = 0, u_max = 0;
  Eigen::MatrixXd Y;
  for (Eigen::Index k = 0; k < r.trajectory.samples(); ++k) {
    req.path->eval(r.trajectory.t[k], 6, Y);
    Eigen::VectorXd x3 = Y.row(0).transpose();  // derivatives 0..6
    Eigen::VectorXd x2 = x3.head(5) + m3 / k2 * x3.segment(2, 5);
    Eigen::VectorXd x1 = x2.head(3) + (m2 * x2.segment(2, 3) - k2 * (x3.head(3) - x2.head(3))) / k1;
    const double F = m1 * x1[2] - k1 * (x2[0] - x1[0]);
    err_u = std::max(err_u, std::abs(r.trajectory.u(k, 0) - F));
    u_max = std::max(u_max, std::abs(F));
    err_q = std::max(
        {err_q, std::abs(r.trajectory.q(k, 0) - x1[0]), std::abs(r.trajectory.q(k, 1) - x2[0]),
         std::abs(r.trajectory.q(k, 2) - x3[0]), std::abs(r.trajectory.v(k, 0) - x1[1])});
  }
  EXPECT_LT(err_u / u_max, 1e-8);
  EXPECT_LT(err_q, 1e-8);
  EXPECT_LT(r.summary.replay_error_max, 1e-8);
}

// Dampers lower the relative degree (4 here) and leave internal dynamics of dimension 2, which
// IDAS integrates; the replay of the input must still track.
TEST(Dae, DampedChainIntegratesItsStableInternalDynamics) {
  Request req = request_text(chain(0.5));
  InversionResult r = invert(req);
  ASSERT_TRUE(r.summary.usable()) << r.summary.message;
  EXPECT_EQ(r.summary.extra.at("relative_degree"), 4);
  EXPECT_EQ(r.summary.extra.at("internal_dynamics_dim"), 2);
  EXPECT_LT(r.summary.extra.at("zero_dynamics_max_real"), 0.0);
  EXPECT_LT(r.summary.path_error_max, 1e-10);
  EXPECT_LT(r.summary.extra.at("servo_residual_d0"), 1e-10);
  EXPECT_LT(r.summary.extra.at("servo_residual_d1"), 1e-8);
  EXPECT_GE(r.summary.replay_error_max, 0.0);
  EXPECT_LT(r.summary.replay_error_max, 1e-7);
}

// Seed 001's flexible-joint arm: relative degree 4 per output, flat. Acceptance: replayed tip
// within 1e-6 m of the 2 s path, constraint residuals on the grid below 1e-8.
TEST(Dae, FlexibleJointArmReplaysWithinOneMicrometre) {
  Request req = load_request_file(test::example("requests/spong_dae.yaml"));
  InversionResult r = invert(req);
  ASSERT_TRUE(r.summary.usable()) << r.summary.message;
  EXPECT_EQ(r.summary.extra.at("relative_degree"), 4);
  EXPECT_EQ(r.summary.extra.at("internal_dynamics_dim"), 0);
  EXPECT_EQ(r.summary.extra.at("servo_affine"), 0.0);  // nonlinear: the quasi-Newton solve
  EXPECT_LT(r.summary.path_error_max, 1e-8);
  // The servo constraint and its derivatives on the returned grid, order by order [m/s^k].
  EXPECT_LT(r.summary.extra.at("servo_residual_d0"), 1e-8);
  EXPECT_LT(r.summary.extra.at("servo_residual_d1"), 1e-8);
  EXPECT_LT(r.summary.extra.at("servo_residual_d2"), 1e-6);
  // The joint form's equations of the motion's Taylor coefficients r_0..r_2 [N·m/s^k], one
  // accepted step before the samples (torques of 17 N·m); r_0 at the samples: residual_max.
  for (int k = 0; k < 3; ++k)
    EXPECT_LT(r.summary.extra.at("motion_residual_d" + std::to_string(k)), 1e-6) << k;
  EXPECT_EQ(r.summary.extra.count("motion_residual_d3"), 0u);
  EXPECT_LT(r.summary.residual_max, 1e-8);
  EXPECT_GE(r.summary.replay_error_max, 0.0);
  EXPECT_LT(r.summary.replay_error_max, 1e-6);
  // The springs deflect (unlike the rigid inverse): the motor leads the link by τ_s / k.
  const Model& m = *req.model;
  const int s1 = m.sensor_index("tau_s1");
  EXPECT_GT(r.trajectory.y.col(s1).cwiseAbs().maxCoeff(), 1.0);
  // At rest at the end the motor torques equal the static gravity torques.
  Request rig = req;
  rig.method = "rigid";
  rig.replay = false;
  InversionResult rr = invert(rig);
  const Eigen::Index last = r.trajectory.samples() - 1;
  EXPECT_NEAR(r.trajectory.u(last, 0), rr.trajectory.u(last, 0), 1e-9);
  EXPECT_NEAR(r.trajectory.u(last, 1), rr.trajectory.u(last, 1), 1e-9);
}

// For a rigid arm the servo-constraint DAE and the rigid inverse are the same problem.
TEST(Dae, RigidArmEqualsTheRigidInverse) {
  const char* yaml = R"(
model:
  name: rigid2
  type: serial_arm
  gravity: 9.81
  links: [{length: 0.5, mass: 1.2, com: 0.2, inertia: 0.03}, {length: 0.4, mass: 0.6, com: 0.2, inertia: 0.01}]
  joints: [{type: rigid, motor_inertia: 1e-4, gear_ratio: 10}, {type: rigid}]
  inputs: [tau1, tau2]
  sensors: [{name: x, kind: tip_x}, {name: y, kind: tip_y}]
  initial: {theta1: 0.2, theta2: 1.0}
method: dae
output: [x, y]
path: {type: circle, center: [0.45, 0.3], radius: 0.1, max_speed: 0.5}
sample_rate: 200
options: {replay: false}
)";
  Request req = request_text(yaml);
  InversionResult d = invert(req);
  ASSERT_TRUE(d.summary.usable()) << d.summary.message;
  req.method = "rigid";
  InversionResult r = invert(req);
  ASSERT_EQ(d.trajectory.samples(), r.trajectory.samples());
  EXPECT_LT((d.trajectory.u - r.trajectory.u).cwiseAbs().maxCoeff(), 1e-8);
  EXPECT_LT((d.trajectory.q - r.trajectory.q).cwiseAbs().maxCoeff(), 1e-9);
}

// Hub-angle output of the single link: collocated, minimum phase. The zero dynamics are the
// beam with its hub held: eigenvalues of M_ηη η̈ + D_ηη η̇ + K_ηη η = 0.
TEST(Dae, HubAngleOfTheFlexibleLinkHasTheClampedBeamAsZeroDynamics) {
  Request req = load_request_file(test::example("requests/temsrad_hub_dae.yaml"));
  InversionResult r = invert(req);
  ASSERT_TRUE(r.summary.usable()) << r.summary.message;
  EXPECT_EQ(r.summary.extra.at("internal_dynamics_dim"), 6);
  EXPECT_LT(r.summary.replay_error_max, 1e-8);
  const auto& link = dynamic_cast<const FlexibleLink&>(*req.model);
  const int n = link.nq() - 1;
  Eigen::MatrixXd Mee = link.M().bottomRightCorner(n, n), Dee = link.D().bottomRightCorner(n, n),
                  Kee = link.K().bottomRightCorner(n, n);
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(2 * n, 2 * n);
  A.topRightCorner(n, n).setIdentity();
  A.bottomLeftCorner(n, n) = -Mee.lu().solve(Kee);
  A.bottomRightCorner(n, n) = -Mee.lu().solve(Dee);
  Eigen::VectorXcd expected = Eigen::EigenSolver<Eigen::MatrixXd>(A).eigenvalues();
  ServoInverse inv(req.model, req.output_index, req.path, 0.0, req.origin);
  Eigen::VectorXcd got = inv.zero_dynamics();
  ASSERT_EQ(got.size(), expected.size());
  auto key = [](const std::complex<double>& a, const std::complex<double>& b) {
    return a.imag() != b.imag() ? a.imag() < b.imag() : a.real() < b.real();
  };
  std::vector<std::complex<double>> g(got.data(), got.data() + got.size()),
      e(expected.data(), expected.data() + expected.size());
  std::sort(g.begin(), g.end(), key);
  std::sort(e.begin(), e.end(), key);
  for (size_t i = 0; i < g.size(); ++i)
    EXPECT_LT(std::abs(g[i] - e[i]), 1e-8 * std::abs(e[i])) << i;
}

// IDAS's iteration matrix takes the servo rows by forward differences on a nonlinear model (3x
// cheaper than the dual jets): on the Sawyer it must be the exact Jacobian to the accuracy of a
// difference quotient, at a state off the path's rest; a linear model's (the flexible link's
// hub) are its constant exact Jacobian.
TEST(Dae, IdasIterationMatrixIsTheExactJacobianToDifferenceAccuracy) {
  for (const char* name : {"sawyer_dae", "temsrad_hub_dae"}) {
    SCOPED_TRACE(name);
    Request req = load_request_file(test::example(std::string("requests/") + name + ".yaml"));
    ServoInverse inv(req.model, req.output_index, req.path, 0.0, req.origin);
    ASSERT_FALSE(inv.differential().empty());
    const int n = req.model->nq(), nx = 2 * n;
    Eigen::VectorXd z = Eigen::VectorXd::Zero(inv.nz());
    z.head(nx) = inv.x0();
    z.tail(req.model->nu()) = inv.u0();
    std::mt19937 gen(7);
    std::uniform_real_distribution<double> jitter(-0.05, 0.05);
    for (int i = 0; i < inv.nz(); ++i) z[i] += jitter(gen);
    const double t = 0.3 * req.path->duration(), cj = 250.0;
    Eigen::MatrixXd exact, iteration;
    inv.dae_jacobian(t, z, cj, exact);
    inv.dae_jacobian(t, z, cj, iteration, ServoInverse::ServoRows::differences);
    ASSERT_EQ(exact.rows(), iteration.rows());
    const double tol = inv.linear() ? 1e-10 : 1e-5;
    for (Eigen::Index r = 0; r < exact.rows(); ++r) {
      const double scale = exact.row(r).cwiseAbs().maxCoeff();
      EXPECT_LT((iteration.row(r) - exact.row(r)).cwiseAbs().maxCoeff(), tol * (1 + scale))
          << "row " << r;
    }
    if (!inv.linear()) EXPECT_GT((iteration - exact).cwiseAbs().maxCoeff(), 0.0);  // differences
  }
}

TEST(Dae, NonMinimumPhaseTipIsRejectedWithItsUnstableZerosAndPointsToBvp) {
  Request req = load_request_file(test::example("requests/temsrad_tip_dae.yaml"));
  std::string msg = inversion_error<InfeasibleError>(req);
  expect_contains(
      msg, {"theta_tip", "non-minimum phase", "3 unstable eigenvalues", "[1/s]", "method: bvp"});
}

TEST(Dae, PathOutOfReachIsRejectedWithTheTime) {
  Request req = load_request_file(test::example("requests/spong_dae.yaml"));
  Request far = request_text(R"(
model: ../models/spong_2link.yaml
method: dae
output: [x_tip, y_tip]
path: {type: rest_to_rest, start: [1.5, 0.2], end: [2.4, 0.2], duration: 1.0}
sample_rate: 200
)");
  std::string msg = inversion_error<InfeasibleError>(far);
  expect_contains(msg, {"t = ", "leaves the workspace"});
}

TEST(Dae, PathTooRoughForTheRelativeDegreeIsRejected) {
  Request req = request_text(R"(
model: ../models/spong_2link.yaml
method: dae
output: [x_tip, y_tip]
path: {type: rest_to_rest, start: [1.5, 0.2], end: [1.0, 0.8], duration: 1.0, order: 7}
)");
  std::string msg = inversion_error<InputError>(req);
  expect_contains(msg, {"x.yaml: path", "continuous only up to derivative 3", "relative degree 4",
                        "needs derivative 4", "order: 9"});
}

// The servo constraints of a model's sensors at a state off its rest (positions, velocities and
// inputs all non-zero): where the tests below take their Jacobians.
struct ServoPoint {
  std::shared_ptr<Model> model;
  Eigen::VectorXd x, u;
  ServoConstraints sc;
  ServoPoint(const std::string& name, const std::vector<std::string>& sensors)
      : model(test::example_model(name)),
        x(state(*model)),
        u(inputs(*model)),
        sc(model, indices(*model, sensors), x, u) {}
  static Eigen::VectorXd state(const Model& model) {
    const int n = model.nq();
    Eigen::VectorXd x(2 * n);
    for (int i = 0; i < 2 * n; ++i)
      x[i] = (i < n ? model.initial_q()[i] : 0.0) + 0.05 * std::sin(1.0 + i);
    return x;
  }
  static Eigen::VectorXd inputs(const Model& model) {
    Eigen::VectorXd u(model.nu());
    for (int j = 0; j < model.nu(); ++j) u[j] = 0.3 + 0.1 * j;
    return u;
  }
  static std::vector<int> indices(const Model& model, const std::vector<std::string>& sensors) {
    std::vector<int> out;
    for (const std::string& s : sensors) out.push_back(model.sensor_index(s));
    return out;
  }
};

// The Jacobian of [φ; ψ] from dual jets against central differences of the Taylor values.
TEST(Dae, ServoJacobiansMatchCentralDifferences) {
  // Relative degrees 4, 2, 3 (jets of degree 4), 6 (the spring chain's far mass: degree 8) and 2
  // with accelerations of order 0 only (degree-2 jets: the flexible arm's tip; the lambda robot's
  // loop, closed by Newton's method, is too noisy for one difference step over all its columns:
  // its Jacobian is checked against the dual one below and by the multibody tests).
  const std::map<std::string, std::vector<std::string>> outputs{
      {"spong_2link", {"x_tip", "y_tip"}},
      {"temsrad_arm", {"theta_hub"}},
      {"sawyer_3dof_elastic", {"hand_x", "hand_y", "hand_z"}},
      {"chain3", {"p3"}},
      {"flexible_2link", {"x_tip", "y_tip"}}};
  for (const auto& [name, sensors] : outputs) {
    const ServoPoint p(name, sensors);
    const auto& [model, x, u, sc] = p;
    const int n = model->nq(), m = model->nu();
    Eigen::MatrixXd J = sc.jacobian(x, u);
    Eigen::MatrixXd Yd = Eigen::MatrixXd::Zero(m, sc.max_relative_degree() + 1);
    const Eigen::VectorXd F0 = sc.residual(Yd, x, u);
    for (int c = 0; c < 2 * n + m; ++c) {
      const double h = 1e-6;
      Eigen::VectorXd xp = x, xm = x, up = u, um = u;
      if (c < 2 * n)
        xp[c] += h, xm[c] -= h;
      else
        up[c - 2 * n] += h, um[c - 2 * n] -= h;
      Eigen::VectorXd fd = (sc.residual(Yd, xp, up) - sc.residual(Yd, xm, um)) / (2 * h);
      // Truncation plus the round-off of the difference quotient (the 4th-derivative rows of
      // the flexible-joint arm are of size k/J_m times the state).
      for (Eigen::Index r = 0; r < J.rows(); ++r)
        EXPECT_NEAR(J(r, c), fd[r], 1e-7 * (1 + std::abs(J(r, c))) + 1e-15 * std::abs(F0[r]) / h)
            << name << " row " << r << " column " << c;
    }
  }
}

// Where the outputs see the accelerations of order 0 only, the Jacobian by the chain rule through
// the residual's Jacobians (what the stable inversion's collocation uses) is the dual jets' one
// and the difference quotients'; other depths decline.
TEST(Dae, ServoJacobianByTheChainRuleIsTheDualOne) {
  const std::map<std::string, std::vector<std::string>> outputs{
      {"flexible_2link", {"x_tip", "y_tip"}},
      {"lambda_model1", {"ee_x", "ee_y"}},
      {"spong_2link", {"x_tip", "y_tip"}}};
  for (const auto& [name, sensors] : outputs) {
    const ServoPoint p(name, sensors);
    const auto& [model, x, u, sc] = p;
    const int n = model->nq(), m = model->nu();
    const Eigen::VectorXd q = x.head(n), v = x.tail(n);
    const Eigen::VectorXd a = model->accelerations(0.0, q, v, u);  // the consistent point
    Eigen::MatrixXd Rq, Rv, Ra, Ru;
    model->residual_jacobians(0.0, q, v, a, u, &Rq, &Rv, &Ra, &Ru);
    const Eigen::MatrixXd Jc = sc.jacobian(x, a, Rq, Rv, Ra, Ru);
    if (name == "spong_2link") {  // relative degree 4: accelerations of order 2 are seen
      EXPECT_EQ(Jc.size(), 0) << name;
      continue;
    }
    const Eigen::MatrixXd J = sc.jacobian(x, u);
    ASSERT_EQ(Jc.rows(), J.rows()) << name;
    ASSERT_EQ(Jc.cols(), J.cols()) << name;
    EXPECT_LE((Jc - J).cwiseAbs().maxCoeff(), 1e-10 * (1 + J.cwiseAbs().maxCoeff())) << name;
    // And against the constraints themselves: Richardson-extrapolated central differences at
    // 1e-4 (the lambda robot's loop, closed by Newton's method to ~1e-12, is too noisy for one
    // step of 1e-6 over all its columns; truncation here is O(h^4)).
    const Eigen::MatrixXd Yd = Eigen::MatrixXd::Zero(m, sc.max_relative_degree() + 1);
    auto central = [&](int c, double h) {
      Eigen::VectorXd xp = x, xm = x, up = u, um = u;
      if (c < 2 * n)
        xp[c] += h, xm[c] -= h;
      else
        up[c - 2 * n] += h, um[c - 2 * n] -= h;
      return Eigen::VectorXd((sc.residual(Yd, xp, up) - sc.residual(Yd, xm, um)) / (2 * h));
    };
    for (int c = 0; c < 2 * n + m; ++c) {
      const Eigen::VectorXd fd = (4 * central(c, 5e-5) - central(c, 1e-4)) / 3;
      for (Eigen::Index r = 0; r < Jc.rows(); ++r)
        EXPECT_NEAR(Jc(r, c), fd[r], 1e-6 * (1 + std::abs(Jc(r, c))))
            << name << " row " << r << " column " << c;
    }
  }
}

// An evaluation near the last one (depth 1: the accelerations of order 0 only) refines them on
// the last one's mass-matrix factors instead of forming M(q) again: the same residual and
// accelerations as a fresh evaluation, to round-off (the lambda robot's residual closes its loop
// by Newton's method: ~1e-12 relative); far away, fresh factors.
TEST(Dae, ServoResidualRefinedOnNearbyFactorsIsTheFreshOne) {
  const std::map<std::string, std::vector<std::string>> outputs{
      {"flexible_2link", {"x_tip", "y_tip"}}, {"lambda_model1", {"ee_x", "ee_y"}}};
  for (const auto& [name, sensors] : outputs) {
    const ServoPoint p(name, sensors);
    const auto& [model, x, u, sc] = p;
    const int n = model->nq(), m = model->nu();
    const Eigen::MatrixXd Yd = Eigen::MatrixXd::Zero(m, sc.max_relative_degree() + 1);
    ServoConstraints::Instant at;
    sc.residual(Yd, x, u, &at);  // factors at x
    ASSERT_EQ(at.qM.size(), n) << name;
    for (double dq : {1e-9, 1e-7, 1e-3}) {  // the last: too far, factorised afresh
      Eigen::VectorXd xn = x;
      for (int i = 0; i < 2 * n; ++i) xn[i] += dq * std::cos(2.0 + i);
      ServoConstraints::Instant fresh, near = at;
      const Eigen::VectorXd Fr = sc.residual(Yd, xn, u, &near), Ff = sc.residual(Yd, xn, u, &fresh);
      EXPECT_LE((Fr - Ff).cwiseAbs().maxCoeff(), 1e-10 * (1 + Ff.cwiseAbs().maxCoeff()))
          << name << " dq " << dq;
      EXPECT_LE((near.a - fresh.a).cwiseAbs().maxCoeff(),
                1e-10 * (1 + fresh.a.cwiseAbs().maxCoeff()))
          << name << " dq " << dq;
      const bool refactorised = (near.qM - xn.head(n)).cwiseAbs().maxCoeff() == 0.0;
      EXPECT_EQ(refactorised, dq > 1e-6) << name << " dq " << dq;
    }
  }
}

// The joint form (the acceleration coefficients as unknowns, the motion's residual coefficients
// as equations) at the motion's own coefficients: its servo rows are the eliminating form's, its
// residual rows vanish; each residual row block k is affine in α_k with the mass matrix M(q) (the
// coefficient k of M(q(τ)) q̈(τ) − f), which is how the iteration's Jacobian is shaped. Depths 3
// (degree-3 jets), 2, 1 (plain numbers) and 5 (degree-8 jets: the chain's far mass).
TEST(Dae, JointFormVanishesOnTheMotionsOwnCoefficientsAndIsAffineInThemWithTheMassMatrix) {
  const std::map<std::string, std::vector<std::string>> outputs{
      {"spong_2link", {"x_tip", "y_tip"}},
      {"sawyer_3dof_elastic", {"hand_x", "hand_y", "hand_z"}},
      {"flexible_2link", {"x_tip", "y_tip"}},
      {"chain3", {"p3"}}};
  std::map<int, int> depths;
  for (const auto& [name, sensors] : outputs) {
    const ServoPoint p(name, sensors);
    const auto& [model, x, u, sc] = p;
    const int n = model->nq(), m = model->nu(), d = sc.depth(), r0 = sc.p() + m;
    ++depths[d];
    // Desired derivatives off zero, so that the servo rows are not the outputs themselves.
    Eigen::MatrixXd Yd(m, sc.max_relative_degree() + 1);
    for (Eigen::Index i = 0; i < Yd.size(); ++i) Yd.data()[i] = 0.1 * std::cos(1.0 + i);
    const Eigen::VectorXd alpha = sc.motion_coefficients(x, u);
    ASSERT_EQ(alpha.size(), n * d) << name;
    Eigen::VectorXd G(r0 + n * d), G0(r0 + n * d);
    sc.joint_residual(Yd, x, u, alpha, G);
    const Eigen::VectorXd F = sc.residual(Yd, x, u);
    EXPECT_LE((G.head(r0) - F).cwiseAbs().maxCoeff(), 1e-10 * (1 + F.cwiseAbs().maxCoeff()))
        << name;
    sc.joint_residual(Yd, x, u, Eigen::VectorXd::Zero(n * d), G0);  // the scale of the rows
    const Eigen::MatrixXd M = model->mass_matrix(x.head(n));
    for (int k = 0; k < d; ++k) {
      // The rows' scale: their terms at α = 0 and the mass matrix times α_k (the stiff joints'
      // k/J_m terms cancel in them: round-off relative to these, not to the vanishing row).
      const auto rk = G.segment(r0 + k * n, n), rk0 = G0.segment(r0 + k * n, n);
      const double scale = 1 + rk0.cwiseAbs().maxCoeff() +
                           M.cwiseAbs().maxCoeff() * alpha.segment(k * n, n).cwiseAbs().sum();
      EXPECT_LE(rk.cwiseAbs().maxCoeff(), 1e-12 * scale) << name << " order " << k;
      // A change of α_k alone moves r_k by M(q) δ (exactly: r_k is affine in α_k).
      for (int j = 0; j < n; ++j) {
        Eigen::VectorXd moved = alpha, G1(G.size());
        moved[k * n + j] += 0.5;
        sc.joint_residual(Yd, x, u, moved, G1);
        const Eigen::VectorXd dr = (G1 - G).segment(r0 + k * n, n) / 0.5;
        EXPECT_LE((dr - M.col(j)).cwiseAbs().maxCoeff(), 1e-11 * scale)
            << name << " order " << k << " column " << j;
      }
    }
  }
  EXPECT_EQ(depths, (std::map<int, int>{{1, 1}, {2, 1}, {3, 1}, {5, 1}}));
}

// Samples of the Spong arm solved in the joint form are the ones the eliminating form solves.
// (1) Single samples from the same guess (1e-6 off the trajectory's), each on a fresh Work: equal
// to 1e-10, and the solved α_0 are the equations of motion's accelerations there. (2) 200
// consecutive samples on one Work each, every guess extrapolated from the samples before (as the
// sampler does): the joint Work then carries its Broyden matrix, the α guess from its last
// solution and the measured contraction from sample to sample (the acceleration up to 100× the
// step tolerance), and must still agree to 1e-10; then the same Work solves in the eliminating
// form (a matrix of the other size: recomputed) and agrees too.
TEST(Dae, JointFormSolvesTheSamplesOfTheEliminatingForm) {
  Request req = load_request_file(test::example("requests/spong_dae.yaml"));
  req.replay = false;
  const InversionResult r = invert(req);
  ASSERT_TRUE(r.summary.usable()) << r.summary.message;
  const ServoInverse inv(req.model, req.output_index, req.path, req.t_start(), req.origin);
  ASSERT_TRUE(inv.joint_form());
  const Model& M = *req.model;
  const int n = M.nq(), na = n * inv.servo().depth();
  const Trajectory& tr = r.trajectory;
  auto state = [&](Eigen::Index k) {
    Eigen::VectorXd x(2 * n);
    x << tr.q.row(k).transpose(), tr.v.row(k).transpose();
    return x;
  };
  auto near = [](const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
    return (a - b).cwiseAbs().maxCoeff() / (1 + b.cwiseAbs().maxCoeff());
  };
  for (Eigen::Index k : {300, 1000, 1700}) {
    const double t = tr.t[k];
    const Eigen::VectorXd x0 = state(k), u0 = tr.u.row(k).transpose();
    Eigen::VectorXd guess = x0, ug = u0;
    for (Eigen::Index i = 0; i < guess.size(); ++i) guess[i] *= 1 + 1e-6 * std::sin(1.0 + i);
    ug *= 1 - 1e-6;
    Eigen::VectorXd xe = guess, ue = ug, xj = guess, uj = ug;
    ServoInverse::Work we, wj;
    wj.joint = true;
    inv.solve_algebraic(t, xe, ue, we);
    inv.solve_algebraic(t, xj, uj, wj);
    ASSERT_EQ(wj.alpha.size(), na) << t;
    EXPECT_GE(wj.jacobians, 1) << t;  // its own iteration matrix (differences of G)
    EXPECT_LE(near(xj, xe), 1e-10) << t;
    EXPECT_LE(near(uj, ue), 1e-10) << t;
    EXPECT_LE(near(xe, x0), 1e-10) << t;
    const Eigen::VectorXd a = M.accelerations(t, xj.head(n), xj.tail(n), uj);
    EXPECT_LE(near(wj.alpha.head(n), a), 1e-9) << t;
  }
  ServoInverse::Work we, wj;
  wj.joint = true;
  double worst_x = 0, worst_u = 0;
  for (Eigen::Index k = 600; k < 800; ++k) {
    Eigen::VectorXd x(2 * n), u(M.nu());
    for (Eigen::Index i = 0; i < 2 * n; ++i) {  // quartic extrapolation, as ServoSampler's
      auto c = [&](Eigen::Index j) { return i < n ? tr.q(k - j, i) : tr.v(k - j, i - n); };
      x[i] = 5 * c(1) - 10 * c(2) + 10 * c(3) - 5 * c(4) + c(5);
    }
    for (Eigen::Index i = 0; i < u.size(); ++i)
      u[i] = 5 * tr.u(k - 1, i) - 10 * tr.u(k - 2, i) + 10 * tr.u(k - 3, i) - 5 * tr.u(k - 4, i) +
             tr.u(k - 5, i);
    Eigen::VectorXd xe = x, ue = u;
    inv.solve_algebraic(tr.t[k], xe, ue, we);
    inv.solve_algebraic(tr.t[k], x, u, wj);  // α: the last sample's solution as the guess
    worst_x = std::max(worst_x, near(x, xe));
    worst_u = std::max(worst_u, near(u, ue));
  }
  EXPECT_LE(worst_x, 1e-10);
  EXPECT_LE(worst_u, 1e-10);
  EXPECT_GT(wj.contraction, 0.0);  // measured and contracting (the iteration's 0.5): what the
  EXPECT_LT(wj.contraction, 0.5);  // acceptance used along the way
  wj.joint = false;
  const Eigen::Index k = 900;
  Eigen::VectorXd x = state(k), u = tr.u.row(k).transpose();
  x *= 1 + 1e-7;
  const long jacobians = wj.jacobians;
  inv.solve_algebraic(tr.t[k], x, u, wj);
  EXPECT_EQ(wj.jacobians, jacobians + 1);
  EXPECT_LE(near(x, state(k)), 1e-10);
}

// The servo constraints' first-order coefficient: the serial arm's own residual along a motion
// (its d/dt ∂L/∂v from the jet), the spatial arm's and the flexible link's by one Dual1 pass —
// both checked above against central differences through the Jacobian and by every replay.
TEST(Dae, ModelsSayWhetherTheyHaveTheirOwnResidualAlongAMotion) {
  EXPECT_TRUE(test::example_model("spong_2link")->has_own_residual_along());
  EXPECT_TRUE(test::example_model("flexible_2link")->has_own_residual_along());
  EXPECT_FALSE(test::example_model("sawyer_3dof_elastic")->has_own_residual_along());
  EXPECT_FALSE(test::example_model("temsrad_arm")->has_own_residual_along());
}

// Seed 002's Fig. 2 as a test: on the flexible-joint arm the rigid input leaves the springs
// ringing after the motion; the flexible (dae) input does not.
TEST(Compare, RigidInputLeavesResidualVibrationThatTheDaeInputRemoves) {
  Comparison c = compare_example("requests/spong_compare.yaml", {"rigid", "dae"}, 0.5);
  ASSERT_EQ(c.methods.size(), 2u);
  const MethodComparison &rigid = c.methods[0], &dae = c.methods[1];
  ASSERT_TRUE(rigid.ok) << rigid.message;
  ASSERT_TRUE(dae.ok) << dae.message;
  EXPECT_GT(rigid.residual_vibration, 1e-5);
  EXPECT_LT(dae.residual_vibration, 1e-7);
  EXPECT_GT(rigid.residual_vibration, 100 * dae.residual_vibration);
  EXPECT_LT(dae.track_max, 1e-7);
  EXPECT_EQ(c.t.size(), rigid.y_plant.rows());
}

TEST(Compare, AFailingMethodIsReportedAndTheOthersStillRun) {
  Comparison c = compare_example("requests/temsrad_rigid.yaml", {"rigid", "dae"}, 0.2);
  ASSERT_EQ(c.methods.size(), 2u);
  EXPECT_TRUE(c.methods[0].ok) << c.methods[0].message;
  EXPECT_FALSE(c.methods[1].ok);
  expect_contains(c.methods[1].message, {"non-minimum phase", "bvp"});
  // The rigid input excites the beam: the tip rings after the path ends.
  EXPECT_GT(c.methods[0].residual_vibration, 1e-4);
}

// bvp chooses its own pre/post-actuation: the comparison grid starts with it, so the plant gets
// the torque that acts before the motion.
TEST(Compare, StableInversionWithChosenPreActuationTracksOnThePlant) {
  Comparison c = compare_example("requests/temsrad_tip_bvp.yaml", {"rigid", "bvp"}, 0.3, 0.0);
  ASSERT_TRUE(c.methods[1].ok) << c.methods[1].message;
  EXPECT_LT(c.t[0], -0.1);
  EXPECT_NEAR(c.t[0], c.methods[1].inversion.t[0], 1e-12);
  EXPECT_LT(c.methods[1].track_max, 1e-6);
  EXPECT_GT(c.methods[0].track_max, 1e-3);
  EXPECT_EQ(c.methods[1].input.rows(), c.t.size());
}

TEST(Compare, APlantWithoutTheRequestsSensorsIsRejected) {
  Request req = load_request_file(test::example("requests/spong_compare.yaml"));
  CompareOptions opt;
  opt.plant = test::example_model("chain3");
  opt.plant_origin = "chain3.yaml";
  try {
    compare(req, opt);
    ADD_FAILURE() << "expected InputError";
  } catch (const InputError& e) {
    expect_contains(e.what(), {"chain3.yaml", "no input tau1"});
  }
}

TEST(Paths, HighOrderSmoothStepIsContinuousToItsOrder) {
  Request req = request_text(chain(0.0));
  EXPECT_EQ(req.path->continuity(), 6);
  Eigen::MatrixXd a, b;
  req.path->eval(1e-12, 8, a);
  for (int k = 1; k <= 6; ++k) EXPECT_LT(std::abs(a(0, k)), 1e-6) << k;
  req.path->eval(1.5, 0, b);
  EXPECT_NEAR(b(0, 0), 0.5, 1e-15);  // symmetric step
  try {
    request_text(R"(
model: ../models/chain3.yaml
method: dae
output: p3
path: {type: rest_to_rest, start: [0], end: [1], duration: 1, order: 8}
)");
    ADD_FAILURE() << "expected InputError";
  } catch (const InputError& e) {
    expect_contains(e.what(), {"path.order = 8", "odd degree 7..17"});
  }
}

// The servo constraints' small LU against Eigen's, on matrices that need row exchanges (zero and
// tiny leading pivots) and on a mass matrix; the factors are reused for a second matrix.
TEST(SmallLU, SolvesLikeAPartialPivotingLU) {
  std::mt19937 g(11);
  std::uniform_real_distribution<double> d(-1, 1);
  flexinv::SmallLU lu;
  for (int n : {1, 2, 4, 7}) {
    for (int trial = 0; trial < 3; ++trial) {
      Mat A(n, n);
      for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) A(i, j) = d(g);
      if (n > 1 && trial == 1) A(0, 0) = 0.0;    // a row exchange is required
      if (n > 1 && trial == 2) A(0, 0) = 1e-14;  // and here advisable
      Vec b(n);
      for (int i = 0; i < n; ++i) b[i] = d(g);
      lu.compute(A);
      const Vec x = lu.solve(b);
      const Vec ref = A.partialPivLu().solve(b);
      EXPECT_LT((x - ref).cwiseAbs().maxCoeff(), 1e-12 * (1 + ref.cwiseAbs().maxCoeff()))
          << "n = " << n << ", trial " << trial;
      EXPECT_LT((A * x - b).cwiseAbs().maxCoeff(), 1e-12) << "n = " << n;
    }
  }
  auto arm = flexinv::test::example_model("spong_2link");
  const Mat M = arm->mass_matrix(arm->initial_q());
  lu.compute(M);
  const Vec b = Vec::LinSpaced(M.rows(), 1.0, 2.0);
  EXPECT_LT((M * lu.solve(b) - b).cwiseAbs().maxCoeff(), 1e-12 * M.cwiseAbs().maxCoeff());
}

// One result contract: a numerical failure is the summary's termination, never an exception.
// An IDAS step budget of one step per output interval cannot integrate the internal dynamics of
// the hub-angle inversion; a tolerance option reaches IDAS (a looser one takes fewer steps).
TEST(Dae, ANumericalFailureIsATerminationNotAnException) {
  const std::string file = test::example("requests/temsrad_hub_dae.yaml");
  std::string text = read_text_file(file);
  Request starved = load_request_text(text + "\ndae: {max_steps: 1}\n", file);
  InversionResult r = invert(starved);
  EXPECT_FALSE(r.summary.usable());
  EXPECT_EQ(r.summary.termination, Termination::step_limit) << r.summary.message;
  EXPECT_NE(r.summary.message.find("IDAS stopped"), std::string::npos) << r.summary.message;
  EXPECT_EQ(r.trajectory.samples(), 0);
  EXPECT_STREQ(r.summary.status(), "failed");
  InversionResult loose =
      invert(load_request_text(text + "\ndae: {rtol: 1e-6, atol: 1e-8}\n", file));
  InversionResult tight = invert(load_request_file(file));
  ASSERT_TRUE(loose.summary.usable()) << loose.summary.message;
  EXPECT_LT(loose.summary.extra.at("ida_steps"), tight.summary.extra.at("ida_steps"));
}
