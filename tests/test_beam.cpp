// Beam finite elements against closed forms: clamped-free and pinned-free Euler–Bernoulli beams,
// and the pinned beam with hub inertia, tip mass and tip inertia (transcendental frequency
// equation), including the FE convergence order; a serial arm's flexible link against the
// cantilever (static base strain, held-joint modes).
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>

#include "problems/beam_fe.hpp"
#include "problems/flexible_link.hpp"
#include "problems/model_io.hpp"
#include "solvers/identification/validate.hpp"

using namespace flexinv;

namespace {

BeamProperties steel_strip(int elements) {
  BeamProperties p;
  p.E = 2.0e11;
  p.I = 1.0e-10;
  p.rho = 0.5;
  p.L = 0.8;
  p.elements = elements;
  return p;
}

double beta_L(const BeamProperties& p, double omega) {
  return p.L * std::pow(p.rho * omega * omega / (p.E * p.I), 0.25);
}

// Determinant of the boundary conditions of φ = A cos βx + B sin βx + C cosh βx + D sinh βx for a
// beam pinned at a hub of inertia Jh with tip mass m and tip inertia Jt (derived from the
// variational boundary terms: EIφ''(0) = −ω²Jhφ'(0), EIφ''(L) = ω²Jtφ'(L), EIφ'''(L) = −ω²mφ(L)).
double pinned_det(const BeamProperties& p, double Jh, double m, double Jt, double beta) {
  const double L = p.L, c = std::cos(beta * L), s = std::sin(beta * L);
  const double ch = std::cosh(beta * L), sh = std::sinh(beta * L);
  const double kh = beta * beta * beta * Jh / p.rho, kt = beta * beta * beta * Jt / p.rho;
  const double km = beta * m / p.rho;
  Eigen::Matrix4d A;
  A << 1, 0, 1, 0,                                           //
      -1, kh, 1, kh,                                         //
      -c + kt * s, -s - kt * c, ch - kt * sh, sh - kt * ch,  //
      s + km * c, -c + km * s, sh + km * ch, ch + km * sh;
  // Scale the hyperbolic growth out so that the sign change is clean.
  return A.determinant() / (ch * ch);
}

// Roots β of pinned_det by scanning and bisection (the first `count` nonzero ones).
std::vector<double> pinned_roots(const BeamProperties& p, double Jh, double m, double Jt,
                                 int count) {
  std::vector<double> roots;
  double b0 = 0.05 / p.L, f0 = pinned_det(p, Jh, m, Jt, b0);
  for (double b = b0 + 0.002 / p.L; roots.size() < static_cast<size_t>(count); b += 0.002 / p.L) {
    double f = pinned_det(p, Jh, m, Jt, b);
    if (f0 * f < 0) {
      double lo = b - 0.002 / p.L, hi = b, flo = f0;
      for (int it = 0; it < 200; ++it) {
        double mid = 0.5 * (lo + hi), fm = pinned_det(p, Jh, m, Jt, mid);
        if (flo * fm <= 0) {
          hi = mid;
        } else {
          lo = mid, flo = fm;
        }
      }
      roots.push_back(0.5 * (lo + hi));
    }
    f0 = f;
  }
  return roots;
}

}  // namespace

TEST(Beam, ClampedFreeMatchesClosedForm) {
  BeamFE fe(steel_strip(40));
  Eigen::VectorXd w = fe.clamped_frequencies({});
  const double ref[3] = {1.875104069, 4.694091133, 7.854757438};
  for (int i = 0; i < 3; ++i)
    EXPECT_NEAR(beta_L(fe.properties(), w[i]), ref[i], 2e-6 * ref[i]) << "mode " << i + 1;
}

TEST(Beam, PinnedFreeWithoutHubInertiaMatchesClosedForm) {
  BeamFE fe(steel_strip(40));
  Eigen::VectorXd w = fe.pinned_frequencies({});
  EXPECT_LT(w[0], 1e-3);  // rigid rotation
  const double ref[3] = {3.926602312, 7.068582745, 10.21017612};
  for (int i = 0; i < 3; ++i)
    EXPECT_NEAR(beta_L(fe.properties(), w[i + 1]), ref[i], 5e-6 * ref[i]) << "mode " << i + 1;
}

TEST(Beam, ClosedFormLimitsOfTheAttachedProblem) {
  // The transcendental equation itself reproduces the textbook limits.
  BeamProperties p = steel_strip(1);
  auto r = pinned_roots(p, 0, 0, 0, 2);
  EXPECT_NEAR(r[0] * p.L, 3.926602312, 1e-8);
  auto rc = pinned_roots(p, 1e9, 0, 0, 1);  // huge hub inertia = clamped
  EXPECT_NEAR(rc[0] * p.L, 1.875104069, 1e-6);
}

TEST(Beam, ConvergesAtFourthOrderWithHubInertiaAndTipMass) {
  const double Jh = 0.02, m = 0.15, Jt = 2e-4;
  BeamProperties p0 = steel_strip(1);
  auto exact = pinned_roots(p0, Jh, m, Jt, 3);
  std::vector<double> err_prev;
  for (int ne : {4, 8, 16, 32}) {
    BeamFE fe(steel_strip(ne));
    Eigen::VectorXd w = fe.pinned_frequencies({Jh, m, Jt});
    std::vector<double> err;
    for (int i = 0; i < 3; ++i) {
      const double om_exact = std::pow(exact[i], 2) * std::sqrt(p0.E * p0.I / p0.rho);
      err.push_back((w[i + 1] - om_exact) / om_exact);
      EXPECT_GT(err.back(), -1e-10) << "FE frequencies converge from above";
    }
    if (!err_prev.empty()) {
      // Halving h divides the error of each mode by ≈ 2^4 once the mode is resolved.
      for (int i = 0; i < 3; ++i) {
        if (err_prev[i] < 1e-9) continue;  // at round-off already
        const double order = std::log2(err_prev[i] / err[i]);
        if (ne >= 16) EXPECT_NEAR(order, 4.0, 0.3) << "mode " << i + 1 << " at " << ne;
      }
    }
    err_prev = err;
  }
  EXPECT_LT(err_prev[0], 1e-7);
  EXPECT_LT(err_prev[2], 1e-5);
}

TEST(FlexibleLink, ReducedModelReproducesTheFeFrequenciesExactly) {
  FlexibleLinkParams p;
  p.beam = steel_strip(24);
  p.J_hub = 0.02, p.m_tip = 0.15, p.J_tip = 2e-4, p.modes = 3;
  FlexibleLink link(p);
  BeamFE fe(p.beam);
  Eigen::VectorXd w = fe.pinned_frequencies({p.J_hub, p.m_tip, p.J_tip});
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(link.omega()[i], w[i + 1], 1e-9 * w[i + 1]);
  // rigid inertia about the hub
  const double J =
      p.J_hub + p.beam.rho * std::pow(p.beam.L, 3) / 3 + p.m_tip * p.beam.L * p.beam.L + p.J_tip;
  EXPECT_NEAR(link.rigid_inertia(), J, 1e-12 * J);
}

TEST(FlexibleLink, ModalDampingRatioIsTheRequestedOne) {
  FlexibleLinkParams p;
  p.beam = steel_strip(24);
  p.J_hub = 0.02, p.m_tip = 0.15, p.zeta = 0.04, p.modes = 3;
  FlexibleLink link(p);
  // eigenvalues of the first-order system: λ = −ζω ± iω√(1−ζ²)
  const int n = link.nq();
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(2 * n, 2 * n);
  A.topRightCorner(n, n).setIdentity();
  Eigen::MatrixXd Minv = link.M().inverse();
  A.bottomLeftCorner(n, n) = -Minv * link.K();
  A.bottomRightCorner(n, n) = -Minv * link.D();
  Eigen::EigenSolver<Eigen::MatrixXd> es(A);
  int found = 0;
  for (int i = 0; i < 2 * n; ++i) {
    std::complex<double> l = es.eigenvalues()[i];
    if (l.imag() <= 1e-6) continue;
    const double zeta = -l.real() / std::abs(l);
    EXPECT_NEAR(zeta, 0.04, 1e-9);
    ++found;
  }
  EXPECT_EQ(found, 3);
}

TEST(FlexibleLink, TooFewModesAreReportedByTheTruncationCheck) {
  FlexibleLinkParams p;
  p.beam = steel_strip(24);
  p.J_hub = 0.02, p.m_tip = 0.05, p.h = 0.002, p.modes = 1;
  p.sensors = {{"w_tip", "tip_deflection", "", Level::position, -1, 0},
               {"eps_base", "strain", "", Level::position, -1, 0.01}};
  FlexibleLink one(p);
  p.modes = 6;
  FlexibleLink six(p);
  auto e1 = one.truncation(), e6 = six.truncation();
  ASSERT_EQ(e1.size(), 2u);
  // The base strain converges slowly with the mode count (it is a second derivative).
  EXPECT_GT(e1[1].rel_error, 0.05);
  EXPECT_LT(e6[1].rel_error, e1[1].rel_error / 5);
  EXPECT_LT(e6[0].rel_error, 1e-3);
  EXPECT_NEAR(e1[0].full, e6[0].full, 1e-15);  // the full-FE reference is independent of modes
  // The full-FE reference is the static response to a unit hub acceleration, the strain as the
  // sensor reads it, (h/2) w'' (it was w'' alone): the beam loaded by −ρ s along it and −m_tip L
  // at its tip bends by M(x) = −[ρ (L³/3 − x L²/2 + x³/6) + m_tip L (L − x)] at x.
  const double L = p.beam.L, x = 0.01;
  const double M = -(p.beam.rho * (L * L * L / 3 - x * L * L / 2 + x * x * x / 6) +
                     p.m_tip * L * (L - x));
  EXPECT_NEAR(e6[1].full, 0.5 * p.h * M / (p.beam.E * p.beam.I), 2e-3 * std::abs(e6[1].full));
}

namespace {

std::string one_link_arm(int modes, double gravity) {
  return "name: one-link\ntype: serial_arm\ngravity: " + std::to_string(gravity) +
         "\nlinks:\n  - {length: 0.5, flexible: {E: 70e9, I: 1.333e-11, rho: 0.108, modes: " +
         std::to_string(modes) +
         ", zeta: 0.01, h: 0.002}}\njoints:\n  - {type: rigid}\npayload: {mass: 0.1}\n"
         "inputs: [tau1]\nsensors:\n  - {name: eps1, kind: strain, link: 1, x: 0.005}\n"
         "initial: {theta1: 0}\n";
}

/// Static equilibrium of the elastic coordinates with the joints held: K_ηη η = −r_η(η = 0).
Vec held_static_state(const Model& m) {
  const int nq = m.nq();
  Vec q = m.initial_q(), z = Vec::Zero(nq), u = Vec::Zero(m.nu()), r(nq);
  std::vector<int> E;
  for (int j = 0; j < nq; ++j)
    if (m.coordinates()[j].rfind("eta", 0) == 0) E.push_back(j);
  Mat dq;
  m.residual_jacobians(0.0, q, z, z, u, &dq, nullptr, nullptr, nullptr);
  m.residual(0.0, q.data(), z.data(), z.data(), u.data(), r.data());
  Mat K(E.size(), E.size());
  Vec rhs(E.size());
  for (size_t i = 0; i < E.size(); ++i) {
    rhs(i) = -r(E[i]);
    for (size_t j = 0; j < E.size(); ++j) K(i, j) = dq(E[i], E[j]);
  }
  const Vec eta = K.ldlt().solve(rhs);
  for (size_t i = 0; i < E.size(); ++i) q(E[i]) = eta(i);
  return q;
}

}  // namespace

TEST(SerialArm, BaseStrainOfAStaticLoadIsTheCantilevers) {
  // A horizontal flexible link held by its joint under gravity (its own weight and a 0.1 kg
  // payload): the bending moment at x is the cantilever's, M(x) = g (m_p (L − x) + ρ (L − x)²/2),
  // and a strain gauge there reads (h/2) M / (EI). The pinned-free basis read ~1e-5 of it.
  const double g = 9.81, L = 0.5, rho = 0.108, mp = 0.1, EI = 70e9 * 1.333e-11, x = 0.005;
  const double eps = 0.001 * g * (mp * (L - x) + 0.5 * rho * (L - x) * (L - x)) / EI;
  for (int modes : {2, 3, 4}) {
    auto m = load_model_text(one_link_arm(modes, g), "<arm>");
    const Vec q = held_static_state(*m);
    const Vec z = Vec::Zero(m->nq());
    const double got = std::abs(m->outputs(q, z, z)(m->sensor_index("eps1")));
    EXPECT_NEAR(got, eps, 0.05 * eps) << modes << " modes";
  }
}

TEST(SerialArm, BaseStrainOfTheFirstOfTwoFlexibleLinksCarriesTheOutboardMoment) {
  // Two horizontal flexible links held by their joints under gravity, a 0.3 kg elbow and a
  // 0.1 kg payload: the moment at x on the first link is that of everything outboard of x,
  // M(x) = g (ρ (L1 − x)²/2 + m_j (L1 − x) + ρ L2 (L1 − x + L2/2) + m_p (L1 + L2 − x)) (the
  // deflections change the lever arms by less than 1e-4). The second link's weight reaches the
  // first link's tip as a moment, which shapes with a free tip cannot carry.
  const double g = 9.81, L = 0.5, rho = 0.108, mj = 0.3, mp = 0.1, EI = 70e9 * 1.333e-11, x = 0.005;
  const double M = g * (0.5 * rho * (L - x) * (L - x) + mj * (L - x) + rho * L * (L - x + 0.5 * L) +
                        mp * (2 * L - x));
  for (int modes : {2, 3, 4}) {
    const std::string link =
        "  - {length: 0.5, flexible: {E: 70e9, I: 1.333e-11, rho: 0.108, "
        "modes: " +
        std::to_string(modes) + ", zeta: 0.01, h: 0.002}}\n";
    auto m = load_model_text("name: two\ntype: serial_arm\ngravity: 9.81\nlinks:\n" + link + link +
                                 "joints:\n  - {type: rigid}\n  - {type: rigid, mass: 0.3}\n"
                                 "payload: {mass: 0.1}\ninputs: [tau1, tau2]\nsensors:\n"
                                 "  - {name: eps1, kind: strain, link: 1, x: 0.005}\n",
                             "<two>");
    const Vec q = held_static_state(*m);
    const Vec z = Vec::Zero(m->nq());
    const double got = std::abs(m->outputs(q, z, z)(m->sensor_index("eps1")));
    EXPECT_NEAR(got, 0.001 * M / EI, 0.05 * 0.001 * M / EI) << modes << " modes";
  }
}

TEST(SerialArm, HeldJointModesAreTheCantileversAtAnyModeCount) {
  // With the joint held, the link's modes are the cantilever's with the payload at its tip: the
  // clamped-free basis gives the FE frequencies exactly at any mode count, and the flexible_link
  // model of the same beam (pinned basis with a hub, 8 modes) agrees within 0.5 %.
  BeamProperties b{70e9, 1.333e-11, 0.108, 0.5, 24};
  const Vec clamped = BeamFE(b).clamped_frequencies({0, 0.1, 0});
  auto link = load_model_text(
      "name: link\ntype: flexible_link\nparameters: {E: 70e9, I: 1.333e-11, rho: 0.108, L: 0.5, "
      "J_hub: 0.002, m_tip: 0.1, J_tip: 0, zeta: 0.01, h: 0.002}\nmodes: 8\ninputs: [tau]\n"
      "sensors:\n  - {name: theta_hub, kind: hub_angle}\n",
      "<link>");
  const double f_link = held_modes(*link, {0}).front().f_hz;
  for (int modes : {1, 2, 4}) {
    auto arm = load_model_text(one_link_arm(modes, 0), "<arm>");
    const std::vector<Peak> held = held_modes(*arm, {0});
    ASSERT_GE(held.size(), 1u);
    EXPECT_NEAR(held.front().f_hz, clamped(0) / (2 * M_PI), 1e-9 * clamped(0)) << modes;
    EXPECT_NEAR(held.front().f_hz, f_link, 0.005 * f_link) << modes;
  }
}
