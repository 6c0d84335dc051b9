// Every model's automatic-differentiation Jacobians against central finite differences, the mass
// matrix against the kinetic energy, and the second directional derivatives of the sensors.
#include <gtest/gtest.h>

#include "problems/beam_fe.hpp"

#include <random>

#include "model_fixtures.hpp"
#include "problems/model.hpp"
#include "problems/model_io.hpp"
#include "problems/serial_arm.hpp"
#include "problems/yaml_field.hpp"
#include "test_support.hpp"

using namespace flexinv;
using flexinv::test::fd_error;

namespace {

struct State {
  Vec q, v, a, u;
};

State random_state(const Model& m, unsigned seed) {
  std::mt19937 g(seed);
  std::uniform_real_distribution<double> d(-1, 1);
  State s{m.initial_q(), Vec(m.nq()), Vec(m.nq()), Vec(m.nu())};
  for (int i = 0; i < m.nq(); ++i) {
    // modal coordinates are deflections [m]: keep them small, angles O(1)
    const double scale = m.coordinate_units()[i] == "m" && m.type() != "spring_chain" ? 0.01 : 0.5;
    s.q[i] += scale * d(g);
    s.v[i] = 2 * scale * d(g);
    s.a[i] = 5 * scale * d(g);
  }
  for (int i = 0; i < m.nu(); ++i) s.u[i] = d(g);
  return s;
}

void check_model(const Model& m) {
  for (unsigned seed : {1u, 2u, 3u}) {
    State s = random_state(m, seed);
    const double t = 0.3;
    Mat Jq, Jv, Ja, Ju;
    m.residual_jacobians(t, s.q, s.v, s.a, s.u, &Jq, &Jv, &Ja, &Ju);
    EXPECT_LT(fd_error(
                  Jq, [&](const Vec& x) { return m.residual(t, x, s.v, s.a, s.u); }, s.q),
              1e-7)
        << m.name() << " dr/dq";
    EXPECT_LT(fd_error(
                  Jv, [&](const Vec& x) { return m.residual(t, s.q, x, s.a, s.u); }, s.v),
              1e-7)
        << m.name() << " dr/dv";
    EXPECT_LT(fd_error(
                  Ja, [&](const Vec& x) { return m.residual(t, s.q, s.v, x, s.u); }, s.a),
              1e-7)
        << m.name() << " dr/da";
    EXPECT_LT(fd_error(
                  Ju, [&](const Vec& x) { return m.residual(t, s.q, s.v, s.a, x); }, s.u),
              1e-7)
        << m.name() << " dr/du";
    // The mass matrix is symmetric positive definite and is the Hessian of T in v.
    EXPECT_LT((Ja - Ja.transpose()).cwiseAbs().maxCoeff(), 1e-12 * Ja.cwiseAbs().maxCoeff());
    EXPECT_EQ(Ja.ldlt().info(), Eigen::Success);
    EXPECT_GT(Eigen::SelfAdjointEigenSolver<Mat>(Ja).eigenvalues().minCoeff(), 0.0) << m.name();
    const double T = m.kinetic_energy(s.q, s.v);
    EXPECT_NEAR(0.5 * s.v.dot(Ja * s.v), T, 1e-12 * std::max(1.0, std::abs(T))) << m.name();
    // A model's own mass matrix (the spatial arm's Newton–Euler sweeps, the serial arm's
    // Lagrangian gradient) is ∂r/∂a.
    EXPECT_LT((m.mass_matrix(s.q) - Ja).cwiseAbs().maxCoeff(), 1e-12 * Ja.cwiseAbs().maxCoeff())
        << m.name() << " mass_matrix";
    // Sensor Jacobians.
    Mat Yq, Yv, Ya;
    m.output_jacobians(s.q, s.v, s.a, &Yq, &Yv, &Ya);
    EXPECT_LT(fd_error(
                  Yq, [&](const Vec& x) { return m.outputs(x, s.v, s.a); }, s.q),
              1e-7);
    EXPECT_LT(fd_error(
                  Yv, [&](const Vec& x) { return m.outputs(s.q, x, s.a); }, s.v),
              1e-7);
    EXPECT_LT(fd_error(
                  Ya, [&](const Vec& x) { return m.outputs(s.q, s.v, x); }, s.a),
              1e-7);
    // Second directional derivative y''[v, v] from nested duals vs a central second difference.
    std::vector<Dual2> Q(m.nq()), V(m.nq()), A(m.nq()), Y(m.ny());
    for (int j = 0; j < m.nq(); ++j) {
      Q[j] = Dual2(Dual1(s.q[j], s.v[j]), Dual1(s.v[j], 0.0));
      V[j] = Dual2(s.v[j]);
      A[j] = Dual2(s.a[j]);
    }
    m.outputs(Q.data(), V.data(), A.data(), Y.data());
    const double h = 1e-4;
    Vec yp = m.outputs(s.q + h * s.v, s.v, s.a), y0 = m.outputs(s.q, s.v, s.a),
        ym = m.outputs(s.q - h * s.v, s.v, s.a);
    for (int i = 0; i < m.ny(); ++i) {
      const double fd = (yp[i] - 2 * y0[i] + ym[i]) / (h * h);
      // The rounding of q ± h v, amplified by the sensor's gradient (a stiff spring's torque),
      // divided by h²: the second difference cannot resolve less.
      const double rounding =
          4e-16 * (Yq.row(i).cwiseAbs() * (s.q.cwiseAbs().array() + 1.0).matrix()).value() /
          (h * h);
      EXPECT_NEAR(Y[i].d.d, fd, 1e-5 * std::max(1.0, std::abs(fd)) + rounding)
          << m.sensors()[i].name;
      EXPECT_NEAR(Y[i].v.v, y0[i], 1e-12 * std::max(1.0, std::abs(y0[i])));
    }
  }
}

}  // namespace

TEST(Jacobians, FlexibleLinkTemsrad) { check_model(*test::example_model("temsrad_arm")); }
TEST(Jacobians, FlexibleLinkOsu) { check_model(*test::example_model("osu_arm")); }
TEST(Jacobians, SpongTwoLinkElasticJoints) { check_model(*test::example_model("spong_2link")); }
TEST(Jacobians, FlexibleTwoLink) { check_model(*test::example_model("flexible_2link")); }
TEST(Jacobians, SpringChain) { check_model(*test::example_model("chain3")); }
TEST(Jacobians, SpatialArmSawyerElasticJoints) {
  check_model(*test::example_model("sawyer_3dof_elastic"));
  check_model(*test::example_model("sawyer_3dof_pd"));  // with the joint_pd effect
  check_model(*test::example_model("sawyer_7dof_elastic"));
}
TEST(Jacobians, PlanarMultibodyWithLoops) {
  for (const char* n : {"four_bar", "slider_crank", "lambda_model1", "lambda_model2"})
    check_model(*test::example_model(n));
}
TEST(Jacobians, MixedArmWithGravityPayloadAndDamping) { check_model(*test::mixed_arm()); }
TEST(Jacobians, RigidModelsOfEveryExample) {
  for (const char* n : {"temsrad_arm", "spong_2link", "flexible_2link", "chain3"})
    check_model(RigidModel(test::example_model(n)));
  check_model(RigidModel(test::mixed_arm()));
}

TEST(SerialArm, OneFlexibleLinkIsTheBeamFeModelInItsBasis) {
  // One flexible link on a joint without inertia, with a tip mass and inertia: the arm's
  // linearisation at rest (its Lagrangian route) must be the FE matrices of the pinned beam,
  // unknowns [θ, w_nodal], reduced to its basis [θ, η] (w = Φ η, Φ the cantilever's shapes).
  auto arm = load_model_text(R"(
type: serial_arm
links: [{length: 0.5, flexible: {E: 7e10, I: 2e-11, rho: 0.3, modes: 3, elements: 20}}]
joints: [{type: rigid}]
payload: {mass: 0.2, inertia: 1e-4}
)",
                             "<arm>");
  BeamFE fe(BeamProperties{7e10, 2e-11, 0.3, 0.5, 20});
  const BeamAttachments att{0.0, 0.2, 1e-4};
  Mat Mfe, Kfe;
  fe.pinned_matrices(att, Mfe, Kfe);
  Mat T = Mat::Zero(fe.ndof() + 1, 4);
  T(0, 0) = 1;
  T.bottomRightCorner(fe.ndof(), 3) = fe.clamped_mode_shapes(att, 3);
  const Mat Ml = T.transpose() * Mfe * T, Kl = T.transpose() * Kfe * T;
  const int n = 4;
  ASSERT_EQ(arm->nq(), n);
  Vec z = Vec::Zero(n), u = Vec::Zero(1);
  Mat Ka, Ma;
  arm->residual_jacobians(0, z, z, z, u, &Ka, nullptr, &Ma, nullptr);
  EXPECT_LT((Ma - Ml).cwiseAbs().maxCoeff(), 1e-12 * Ml.cwiseAbs().maxCoeff());
  EXPECT_LT((Ka - Kl).cwiseAbs().maxCoeff(), 1e-9 * Kl.cwiseAbs().maxCoeff());
}

// The serial arm's residual (a hand-written reverse sweep of the kinematics) against Lagrange's
// equations evaluated independently by nested forward-mode duals of its energy functions:
//   r_i = ∂²T/∂v_i∂q · v + ∂²T/∂v_i∂v · a − ∂(T − V_g)/∂q_i + ∂V_e/∂q_i + ∂R/∂v_i − (B u)_i.
TEST(SerialArm, ReverseSweepResidualEqualsLagrangesEquationsByNestedDuals) {
  for (auto model : {test::example_model("spong_2link"), test::example_model("flexible_2link"),
                     test::mixed_arm()}) {
    auto* arm = dynamic_cast<const SerialArm*>(model.get());
    ASSERT_NE(arm, nullptr);
    const int n = arm->nq();
    for (unsigned seed : {4u, 5u}) {
      State s = random_state(*arm, seed);
      Mat Bu;
      arm->residual_jacobians(0.0, s.q, s.v, s.a, s.u, nullptr, nullptr, nullptr, &Bu);
      Vec ref = Bu * s.u;  // −B u
      for (int i = 0; i < n; ++i) {
        // d/dt ∂T/∂v_i: mixed derivative of T(q + β v, v + α e_i + β a).
        std::vector<Dual2> Q(n), V(n);
        for (int j = 0; j < n; ++j) {
          Q[j] = Dual2(Dual1(s.q[j], s.v[j]), Dual1(0.0, 0.0));
          V[j] = Dual2(Dual1(s.v[j], s.a[j]), Dual1(j == i ? 1.0 : 0.0, 0.0));
        }
        Dual2 T2, G2;
        arm->energy_t(Q.data(), V.data(), T2, G2);
        // ∂(T − V_g − V_e)/∂q_i and ∂R/∂v_i.
        std::vector<Dual1> Q1(n), V1(n), Z1(n);
        for (int j = 0; j < n; ++j) {
          Q1[j] = Dual1(s.q[j], j == i ? 1.0 : 0.0);
          V1[j] = Dual1(s.v[j], 0.0);
        }
        std::vector<Dual2> Qd(n), Vd(n);
        for (int j = 0; j < n; ++j) Qd[j] = Dual2(Q1[j]), Vd[j] = Dual2(V1[j]);
        Dual2 T1, G1;
        arm->energy_t(Qd.data(), Vd.data(), T1, G1);
        const Dual1 E1 = arm->elastic_t(Q1.data());
        for (int j = 0; j < n; ++j)
          V1[j] = Dual1(s.v[j], j == i ? 1.0 : 0.0), Z1[j] = Dual1(s.q[j]);
        const Dual1 R1 = arm->dissipation_t(Z1.data(), V1.data());
        ref[i] += T2.d.d - T1.v.d + G1.v.d + E1.d + R1.d;
      }
      const Vec r = arm->residual(0.0, s.q, s.v, s.a, s.u);
      EXPECT_LT((r - ref).cwiseAbs().maxCoeff(), 1e-12 * (1 + ref.cwiseAbs().maxCoeff()))
          << arm->name() << "\n"
          << r.transpose() << "\n"
          << ref.transpose();
    }
  }
}

// The residual along a motion (the serial arm takes d/dt ∂L/∂v from the time jets themselves,
// shifting their coefficients) equals the residual on the same jets (a time-dual for d/dt),
// coefficient by coefficient up to K − 1, for a random polynomial motion q(τ) of degree K + 2.
// `own`: the model has its own residual_along (the serial arm, and effects around it), which
// leaves coefficient K unspecified (NaN) — proof that it, not the fallback, ran.
template <int K>
void check_residual_along(const Model& m, unsigned seed, bool own) {
  std::mt19937 g(seed);
  std::uniform_real_distribution<double> d(-1, 1);
  const int n = m.nq(), nu = m.nu();
  std::vector<Jet<K>> Q(n), V(n), A(n), U(nu), R(n), Ra(n);
  for (int i = 0; i < n; ++i) {
    const double scale = m.coordinate_units()[i] == "m" && m.type() != "spring_chain" ? 0.01 : 0.5;
    std::array<double, K + 3> c;
    for (double& ck : c) ck = scale * d(g);
    c[0] += m.initial_q()[i];
    for (int k = 0; k <= K; ++k) {
      Q[i].c[k] = c[k];
      V[i].c[k] = (k + 1) * c[k + 1];
      A[i].c[k] = (k + 1) * (k + 2) * c[k + 2];
    }
  }
  for (int j = 0; j < nu; ++j)
    for (int k = 0; k <= K; ++k) U[j].c[k] = d(g);
  m.residual(0.3, Q.data(), V.data(), A.data(), U.data(), R.data());
  m.residual_along(0.3, Q.data(), V.data(), A.data(), U.data(), Ra.data());
  bool top_unspecified = false;
  for (int i = 0; i < n; ++i) top_unspecified = top_unspecified || std::isnan(Ra[i].c[K]);
  EXPECT_EQ(top_unspecified, own) << m.name() << " on Jet<" << K << ">";
  for (int k = 0; k < K; ++k) {
    double size = 0;
    for (int i = 0; i < n; ++i) size = std::max(size, std::abs(R[i].c[k]));
    for (int i = 0; i < n; ++i)
      EXPECT_NEAR(Ra[i].c[k], R[i].c[k], 1e-12 * (1 + size))
          << m.name() << ": coefficient " << k << " of r_" << i << " on Jet<" << K << ">";
  }
}

TEST(Model, ResidualAlongAMotionEqualsTheResidualOnItsJets) {
  // The serial arms (rigid and elastic joints, flexible links, gravity, payload) have their own
  // residual along a motion; the single link stands for the models that fall back to the
  // residual (there the comparison is trivially equal: it checks the dispatch only).
  std::vector<std::shared_ptr<const Model>> models;
  for (const char* name : {"temsrad_arm", "spong_2link", "flexible_2link", "kuka_kr300_axis1"})
    models.push_back(test::example_model(name));
  models.push_back(test::mixed_arm());
  // Effects around a serial arm: their terms hold pointwise, the arm's along the motion.
  std::string spong = read_text_file(test::example("models/spong_2link.yaml"));
  spong +=
      "\neffects:\n  - {type: coulomb_friction, input: tau1, tau_c: 0.1, dv: 0.05}\n"
      "  - {type: motor_electrical, input: tau2, R: 1.6, L: 1e-3, k_t: 0.26, k_e: 0.26}\n"
      "  - {type: amplitude_dependent_stiffness, input: tau1, kappa: 50}\n";
  models.push_back(load_model_text(spong, "<spong with effects>"));
  for (const auto& m : models) {
    const bool own = m->type() == "serial_arm";  // effects around an arm carry its type
    for (unsigned seed : {7u, 8u}) {
      check_residual_along<2>(*m, seed, own);
      check_residual_along<3>(*m, seed, own);
      check_residual_along<8>(*m, seed, own);
    }
  }
}

// The serial arm's mass matrix from the Hessian of T equals ∂r/∂a of the Lagrange residual.
TEST(SerialArm, MassMatrixOverrideEqualsTheResidualsAccelerationJacobian) {
  for (auto model : {test::example_model("spong_2link"), test::example_model("flexible_2link"),
                     test::mixed_arm()}) {
    const int n = model->nq();
    Eigen::VectorXd q = model->initial_q(), z = Eigen::VectorXd::Zero(n),
                    u = Eigen::VectorXd::Zero(model->nu());
    for (int i = 0; i < n; ++i) q[i] += 0.1 * std::cos(2.0 + i);
    Eigen::MatrixXd Ma;
    model->residual_jacobians(0.0, q, z, z, u, nullptr, nullptr, &Ma, nullptr);
    Eigen::MatrixXd M = model->mass_matrix(q);
    EXPECT_LT((M - Ma).cwiseAbs().maxCoeff(), 1e-13 * Ma.cwiseAbs().maxCoeff()) << model->name();
  }
}
