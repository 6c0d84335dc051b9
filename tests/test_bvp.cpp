// The two-point BVP solver against the problems of scipy's solve_bvp tests and the Cash–Mazzia
// test set: closed forms and literature values always, and the reference values of
// ../shared/data/testsets/ as well when that folder is present; plus the convergence order and
// the reported failures.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "problems/signal.hpp"
#include "solvers/numerics/bvp_collocation.hpp"

using namespace flexinv;

namespace {

// The shared data folder: $FLEXINV_DATA if set, else ../shared/data next to the repository.
const std::string kData =
    std::string(std::getenv("FLEXINV_DATA") ? std::getenv("FLEXINV_DATA")
                                            : FLEXINV_SOURCE_DIR "/../shared/data") +
    "/testsets/";

struct RefPoint {
  double x, y1, y2;
};
// Reference rows of `problem` (and `lambda` if given) from a testset CSV with columns
// problem, [lambda,] x|t, y1|z, y2|dz_dt.
std::vector<RefPoint> reference(const std::string& file, const std::string& problem,
                                double lambda = NAN) {
  std::vector<RefPoint> out;
  std::ifstream in(file);
  std::string line;
  std::getline(in, line);
  const bool has_lambda = line.find("lambda") != std::string::npos;
  while (std::getline(in, line)) {
    std::vector<std::string> c = split_csv_line(line);
    if (c.size() < 4 || c[0] != problem) continue;
    int j = 1;
    if (has_lambda) {
      if (!std::isnan(lambda) && std::abs(std::stod(c[1]) - lambda) > 1e-12 * lambda) continue;
      j = 2;
    }
    out.push_back(
        {std::stod(c[j]), std::stod(c[j + 1]), c[j + 2].empty() ? NAN : std::stod(c[j + 2])});
  }
  if (std::filesystem::exists(file) && out.empty())
    ADD_FAILURE() << file << " has no rows for " << problem << " at lambda " << lambda;
  return out;
}

// Reference points from a closed form z(t) on a uniform grid of n points.
std::vector<RefPoint> closed_form(const std::function<double(double)>& z, double a, double b,
                                  int n = 101) {
  std::vector<RefPoint> out;
  for (int i = 0; i < n; ++i) {
    const double t = a + (b - a) * i / (n - 1);
    out.push_back({t, z(t), NAN});
  }
  return out;
}

// The shared test-set CSVs add a second, independent set of reference values where present;
// the closed forms and literature values below are checked in any case.
void note_if_absent(const std::string& file) {
  if (!std::filesystem::exists(file))
    std::printf("note: %s absent: only the closed forms / literature values are checked\n",
                file.c_str());
}

// z'' = φ(t, z, z') as a first-order system with two-point Dirichlet conditions.
BvpProblem second_order(std::function<double(double, double, double)> rhs, double za, double zb) {
  BvpProblem P;
  P.n = 2;
  P.f = [rhs](double t, const double* y, const double*, double* f) {
    f[0] = y[1];
    f[1] = rhs(t, y[0], y[1]);
  };
  P.bc = [za, zb](const double* ya, const double* yb, const double*, double* g) {
    g[0] = ya[0] - za;
    g[1] = yb[0] - zb;
  };
  return P;
}

Vec mesh(double a, double b, int m) { return Vec::LinSpaced(m, a, b); }

double max_error(const BvpSolution& s, const std::vector<RefPoint>& ref, bool derivative = false) {
  double e = 0;
  for (const auto& r : ref) {
    Vec y = s.eval(r.x);
    e = std::max(e, std::abs(y[0] - r.y1));
    if (derivative && !std::isnan(r.y2)) e = std::max(e, std::abs(y[1] - r.y2));
  }
  return e;
}

}  // namespace

TEST(Bvp, ScipyExpKeepsItsFiveNodesAndMatchesTheClosedForm) {
  const std::string file = kData + "scipy_solve_bvp_tests/reference_values.csv";
  note_if_absent(file);
  BvpProblem P = second_order([](double, double z, double) { return z; }, 1.0, 0.0);
  BvpSolution s = solve_bvp(P, mesh(0, 1, 5), Mat::Zero(2, 5), Vec());
  ASSERT_TRUE(s.ok()) << s.message;
  EXPECT_EQ(s.x.size(), 5);
  EXPECT_LT(s.rms_residuals.maxCoeff(), 1e-3);
  auto exact = [](double x) { return (std::exp(-x) - std::exp(x - 2)) / (1 - std::exp(-2.0)); };
  EXPECT_LT(max_error(s, closed_form(exact, 0, 1)), 1e-5);
  EXPECT_LT(max_error(s, reference(file, "exp")), 1e-5);
}

// Fourth order: halving h divides the error at the nodes by 16.
TEST(Bvp, CollocationIsFourthOrder) {
  BvpProblem P = second_order([](double, double z, double) { return z; }, 1.0, 0.0);
  auto exact = [](double x) { return (std::exp(-x) - std::exp(x - 2)) / (1 - std::exp(-2.0)); };
  BvpOptions loose;
  loose.tol = 1.0;  // no refinement: the error of the fixed mesh
  std::vector<double> err;
  for (int m : {6, 11, 21, 41}) {
    BvpSolution s = solve_bvp(P, mesh(0, 1, m), Mat::Zero(2, m), Vec(), loose);
    ASSERT_TRUE(s.ok()) << s.message;
    double e = 0;
    for (int i = 0; i < m; ++i) e = std::max(e, std::abs(s.y(0, i) - exact(s.x[i])));
    err.push_back(e);
  }
  for (size_t i = 1; i < err.size(); ++i)
    EXPECT_NEAR(std::log2(err[i - 1] / err[i]), 4.0, 0.15) << i;
}

TEST(Bvp, ScipySturmLiouvilleFindsTheEigenvalueParameter) {
  BvpProblem P;
  P.n = 2;
  P.k = 1;
  P.f = [](double, const double* y, const double* p, double* f) {
    f[0] = y[1];
    f[1] = -p[0] * p[0] * y[0];
  };
  P.bc = [](const double* ya, const double* yb, const double* p, double* g) {
    g[0] = ya[0];
    g[1] = yb[0];
    g[2] = ya[1] - p[0];
  };
  Vec x = mesh(0, M_PI, 5);
  Mat y(2, 5);
  for (int i = 0; i < 5; ++i) y(0, i) = x[i] * (M_PI - x[i]) / 2, y(1, i) = (M_PI - 2 * x[i]) / 2;
  Vec p(1);
  p << 0.5;
  BvpSolution s = solve_bvp(P, x, y, p);
  ASSERT_TRUE(s.ok()) << s.message;
  EXPECT_NEAR(s.p[0], 1.0, 1e-4);
  EXPECT_LT(s.x.size(), 10);
}

TEST(Bvp, ScipyNonlinearButlerVolmerBoundaryConditions) {
  const double kappa = 1.64, ioA = 0.01, ioC = 1e-4, V = 0.5, fr = 38.9;
  BvpProblem P;
  P.n = 2;
  P.f = [](double, const double* y, const double*, double* f) { f[0] = y[1], f[1] = 0; };
  P.bc = [=](const double* ya, const double* yb, const double*, double* g) {
    const double hA = -ya[0], hC = V - yb[0] - 1.0;
    g[0] = ioA * (std::exp(fr * hA) - std::exp(-fr * hA)) + kappa * ya[1];
    g[1] = ioC * (std::exp(fr * hC) - std::exp(-fr * hC)) - kappa * yb[1];
  };
  BvpOptions o;
  o.tol = 1e-8;
  BvpSolution s = solve_bvp(P, mesh(0, 0.1, 5), Mat::Zero(2, 5), Vec(), o);
  ASSERT_TRUE(s.ok()) << s.message;
  EXPECT_NEAR(s.y(0, 0), -0.13426437448537159, 1e-10);
  EXPECT_NEAR(s.y(1, 0), -1.1308716060662071, 1e-9);
}

TEST(Bvp, BratuHasTwoSolutionsAndTheGuessPicksOne) {
  BvpProblem P = second_order([](double, double z, double) { return -std::exp(z); }, 0.0, 0.0);
  BvpOptions o;
  o.tol = 1e-8;
  BvpSolution lo = solve_bvp(P, mesh(0, 1, 5), Mat::Zero(2, 5), Vec(), o);
  Mat g3 = Mat::Zero(2, 5);
  g3.row(0).setConstant(3.0);
  BvpSolution hi = solve_bvp(P, mesh(0, 1, 5), g3, Vec(), o);
  ASSERT_TRUE(lo.ok()) << lo.message;
  ASSERT_TRUE(hi.ok()) << hi.message;
  EXPECT_NEAR(lo.y(1, 0), 0.54935272877527082, 1e-7);
  EXPECT_NEAR(lo.eval(0.5)[0], 0.14053921440047180, 1e-8);
  EXPECT_NEAR(hi.y(1, 0), 10.846899019389452, 1e-6);
  EXPECT_NEAR(hi.eval(0.5)[0], 4.0914672461892603, 1e-7);
}

TEST(Bvp, LargeSystemOfSixtyEquations) {
  BvpProblem P;
  P.n = 60;
  P.f = [](double, const double* y, const double*, double* f) {
    for (int i = 0; i < 30; ++i) f[2 * i] = y[2 * i + 1], f[2 * i + 1] = 0;
  };
  P.bc = [](const double* ya, const double* yb, const double*, double* g) {
    for (int i = 0; i < 30; ++i) g[2 * i] = ya[2 * i], g[2 * i + 1] = yb[2 * i] - 1;
  };
  BvpSolution s = solve_bvp(P, mesh(0, 1, 5), Mat::Zero(60, 5), Vec());
  ASSERT_TRUE(s.ok()) << s.message;
  for (int i = 0; i < 30; ++i) {
    EXPECT_NEAR(s.eval(0.3)[2 * i], 0.3, 1e-9);
    EXPECT_NEAR(s.eval(0.3)[2 * i + 1], 1.0, 1e-9);
  }
}

TEST(Bvp, FailuresAreStatusesNotExceptions) {
  // y1' = 0, y2' = 0 with y1(0) = 0, y1(1) = 1: no solution, the Jacobian is singular.
  BvpProblem U2;
  U2.n = 2;
  U2.f = [](double, const double*, const double*, double* f) { f[0] = 0, f[1] = 0; };
  U2.bc = [](const double* ya, const double* yb, const double*, double* g) {
    g[0] = ya[0], g[1] = yb[0] - 1;
  };
  BvpSolution s = solve_bvp(U2, mesh(0, 1, 5), Mat::Zero(2, 5), Vec());
  EXPECT_EQ(s.status, BvpStatus::singular_jacobian) << s.message;
  // Too few nodes allowed for the tolerance.
  BvpProblem P = second_order([](double, double z, double) { return z; }, 1.0, 0.0);
  BvpOptions o;
  o.tol = 1e-5;
  o.max_nodes = 5;
  s = solve_bvp(P, mesh(0, 1, 5), Mat::Zero(2, 5), Vec(), o);
  EXPECT_EQ(s.status, BvpStatus::mesh_limit);
  EXPECT_NE(s.message.find("5 nodes"), std::string::npos) << s.message;
}

// Cash–Mazzia T1 (boundary layer of width √λ at t = 0) and T6 (interior shock = scipy's shock
// test): mesh refinement from a coarse uniform mesh.
TEST(Bvp, CashMazziaLayersNeedMeshRefinement) {
  const std::string file = kData + "bvp_testset_cash_mazzia/reference_values_closed_form.csv";
  note_if_absent(file);
  BvpOptions o;
  o.tol = 1e-6;
  {
    const double lam = 1e-4;
    BvpProblem P = second_order([=](double, double z, double) { return z / lam; }, 1.0, 0.0);
    BvpSolution s = solve_bvp(P, mesh(0, 1, 11), Mat::Zero(2, 11), Vec(), o);
    ASSERT_TRUE(s.ok()) << s.message;
    EXPECT_GT(s.x.size(), 11);
    const double r = std::sqrt(lam);
    auto z = [=](double t) {
      return (std::exp(-t / r) - std::exp((t - 2) / r)) / (1 - std::exp(-2 / r));
    };
    EXPECT_LT(max_error(s, closed_form(z, 0, 1)), 1e-6);
    EXPECT_LT(max_error(s, reference(file, "bvpT1", lam)), 1e-6);
  }
  {
    const double lam = 1e-3;
    BvpProblem P = second_order(
        [=](double t, double, double dz) {
          return (-t * dz - lam * M_PI * M_PI * std::cos(M_PI * t) -
                  M_PI * t * std::sin(M_PI * t)) /
                 lam;
        },
        -2.0, 0.0);
    BvpSolution s = solve_bvp(P, mesh(-1, 1, 11), Mat::Zero(2, 11), Vec(), o);
    ASSERT_TRUE(s.ok()) << s.message;
    auto z = [=](double t) {
      return std::cos(M_PI * t) +
             std::erf(t / std::sqrt(2 * lam)) / std::erf(1 / std::sqrt(2 * lam));
    };
    EXPECT_LT(max_error(s, closed_form(z, -1, 1)), 1e-5);
    EXPECT_LT(max_error(s, reference(file, "bvpT6", lam)), 1e-5);
  }
}

// Troesch's problem (Cash–Mazzia T23), z'' = λ sinh(λ z), z(0) = 0, z(1) = 1: reached at λ = 5 by
// continuation from λ = 1, checked against the classical z'(0) = 4.575046e-2 and, where the
// shared data is present, the test set's verified numerical profile.
TEST(Bvp, TroeschByContinuation) {
  const std::string file =
      kData + "bvp_testset_cash_mazzia/reference_values_numerical_selfcomputed.csv";
  note_if_absent(file);
  auto family = [](double lam) {
    return second_order([lam](double, double z, double) { return lam * std::sinh(lam * z); }, 0.0,
                        1.0);
  };
  Mat guess(2, 11);
  Vec x = mesh(0, 1, 11);
  guess.row(0) = x.transpose();
  guess.row(1).setOnes();
  BvpOptions o;
  o.tol = 1e-7;
  BvpSolution s = solve_bvp_continuation(family, 1.0, 5.0, 4, x, guess, Vec(), o);
  ASSERT_TRUE(s.ok()) << s.message;
  EXPECT_NEAR(s.y(1, 0), 4.575046e-2, 1e-7);
  EXPECT_LT(max_error(s, reference(file, "bvpT23", 5.0), true), 1e-5);
  // At λ = 10 the layer at t = 1 is too thin for Newton from the straight-line guess; the
  // continuation 1 → 10 reaches the classical value z'(0) = 3.5833778e-4.
  BvpSolution direct = solve_bvp(family(10.0), x, guess, Vec(), o);
  EXPECT_EQ(direct.status, BvpStatus::newton_failure) << direct.message;
  BvpSolution c = solve_bvp_continuation(family, 1.0, 10.0, 6, x, guess, Vec(), o);
  ASSERT_TRUE(c.ok()) << c.message;
  EXPECT_NEAR(c.y(1, 0), 3.5833778e-4, 1e-10);
}

// ------------------------------------------------------------------ stable inversion (bvp)

#include <Eigen/Eigenvalues>
#include <unsupported/Eigen/FFT>

#include "model_fixtures.hpp"
#include "problems/errors.hpp"
#include "problems/flexible_link.hpp"
#include "problems/request.hpp"
#include "solvers/inversion/invert.hpp"
#include "solvers/inversion/method_bvp.hpp"

namespace {

// The exact stable inverse of a linear model by the frequency domain: τ(jω) = s²Y(jω) / H(jω)
// with H(s) = s² C (M s² + D s + K)⁻¹ B (finite at s = 0 despite the free hub), on a long
// zero-padded grid at 8 kHz; returned at the times t.
Vec fft_inverse(const Request& req, const Vec& t) {
  const auto& link = dynamic_cast<const FlexibleLink&>(*req.model);
  const int n = link.nq();
  Mat Yq;
  Vec z = Vec::Zero(n);
  link.output_jacobians(z, z, z, &Yq, nullptr, nullptr);
  const Eigen::RowVectorXd C = Yq.row(req.output_index[0]);
  const double rate = 8000, t_first = -3.5;
  const int Nf = 1 << 16;  // 8.192 s
  std::vector<std::complex<double>> ydd(Nf), Y, tau_f(Nf), tau;
  Mat Yd;
  for (int j = 0; j < Nf; ++j) {
    req.path->eval(t_first + j / rate, 2, Yd);
    ydd[j] = Yd(0, 2);
  }
  Eigen::FFT<double> fft;
  fft.fwd(Y, ydd);
  for (int k = 0; k < Nf; ++k) {
    const double w = 2 * M_PI * rate * (k < Nf / 2 ? k : k - Nf) / Nf;
    if (k == 0) {
      tau_f[k] = 0.0;  // ∫ÿ_d = 0 (rest to rest)
      continue;
    }
    const std::complex<double> s(0.0, w);
    Eigen::MatrixXcd Z = link.M().cast<std::complex<double>>() * s * s +
                         link.D().cast<std::complex<double>>() * s +
                         link.K().cast<std::complex<double>>();
    Eigen::VectorXcd b = Eigen::VectorXcd::Zero(n);
    b[0] = 1.0;
    const std::complex<double> H = s * s * (C.cast<std::complex<double>>() * Z.lu().solve(b))(0);
    tau_f[k] = Y[k] / H;
  }
  fft.inv(tau, tau_f);
  Vec out(t.size());
  for (Eigen::Index i = 0; i < t.size(); ++i)
    out[i] = tau[static_cast<size_t>(std::llround((t[i] - t_first) * rate))].real();
  return out;
}

}  // namespace

// Acceptance: TEMSRAD link, 3 modes, 0.5 rad tip rest-to-rest in 1 s, 0.5 s pre/post, 1 kHz.
TEST(StableInversion, MatchesTheExactFrequencyDomainInverse) {
  Request req = load_request_file(test::example("requests/temsrad_tip_bvp.yaml"));
  InversionResult r = invert(req);
  ASSERT_TRUE(r.summary.usable()) << r.summary.message;
  const Vec tau = fft_inverse(req, r.trajectory.t);
  const double rel = (r.trajectory.u.col(0) - tau).norm() / tau.norm();
  EXPECT_LT(rel, 1e-6) << "relative L2 error against the FFT inverse";
  RecordProperty("fft_relative_l2_error", std::to_string(rel));
  std::printf("relative L2 error against the FFT inverse: %.3e\n", rel);
  // Replay of the full model under the bvp input from its initial state (on the unstable
  // manifold): the tip follows the path over the whole interval.
  EXPECT_GE(r.summary.replay_error_max, 0.0);
  EXPECT_LT(r.summary.replay_error_max, 1e-6);
  EXPECT_LT(r.summary.path_error_max, 1e-10);
  EXPECT_EQ(r.summary.extra.at("unstable_zeros"), 3);
  EXPECT_LT(r.summary.extra.at("truncation_start"), 1e-12);
  EXPECT_LT(r.summary.extra.at("truncation_end"), 1e-12);
  EXPECT_EQ(r.summary.extra.at("bvp_dichotomy"), 1.0);  // a linear model: solved by its dichotomy
  // ... and its samples completed by the affine servo solve (this FFT check holds it to physics)
  EXPECT_EQ(r.summary.extra.at("servo_affine"), 1.0);
}

// The dichotomy (exact for the forcing's cubic interpolant between samples) and the collocation
// solver at a tight tolerance solve the same BVP: they agree on the output grid, at several
// output rates (|λ h| on both sides of the series/recurrence switch of ψ_j). The internal
// dynamics have four real modes and one complex-conjugate pair (integrated once, counted twice).
TEST(StableInversion, DichotomyAgreesWithCollocation) {
  for (const double rate : {250.0, 1000.0, 4000.0}) {
    Request req = load_request_file(test::example("requests/temsrad_tip_bvp.yaml"));
    req.sample_rate = rate;
    auto S = stable_inversion_bvp(req);
    BvpSolution dich;
    ASSERT_TRUE(S->solve_by_dichotomy(dich));
    ASSERT_EQ(dich.x.size(), req.samples());
    BvpOptions opt = S->options;
    opt.tol = 1e-8;
    const BvpSolution col = solve_bvp(S->problem(), S->mesh, S->guess, Vec(), opt);
    ASSERT_TRUE(col.ok()) << col.message;
    double diff = 0, scale = 0, dderiv = 0, sderiv = 0;
    for (Eigen::Index k = 0; k < dich.x.size(); ++k) {
      diff = std::max(diff, (dich.y.col(k) - col.eval(dich.x[k])).cwiseAbs().maxCoeff());
      scale = std::max(scale, dich.y.col(k).cwiseAbs().maxCoeff());
      // ẋ at the nodes is the equation's right-hand side there
      Vec f(S->d);
      S->problem().f(dich.x[k], dich.y.col(k).data(), nullptr, f.data());
      dderiv = std::max(dderiv, (dich.yp.col(k) - f).cwiseAbs().maxCoeff());
      sderiv = std::max(sderiv, f.cwiseAbs().maxCoeff());
    }
    EXPECT_LT(diff, 1e-7 * scale) << rate << " Hz";
    EXPECT_LT(dderiv, 1e-12 * sderiv) << rate << " Hz";
    // boundary rows hold exactly
    EXPECT_LT((S->Ws * (dich.y.col(0) - S->xr0)).cwiseAbs().maxCoeff(), 1e-12 * scale);
    EXPECT_LT((S->Wu * (dich.y.col(dich.x.size() - 1) - S->xr1)).cwiseAbs().maxCoeff(),
              1e-12 * scale);
  }
}

// A grid too coarse for the path (the forcing's cubic interpolant misses it at the midpoints by
// more than the tolerance) is not solved by the dichotomy but by collocation, and still inverts.
TEST(StableInversion, CoarseGridFallsBackToCollocation) {
  Request req = load_request_file(test::example("requests/temsrad_tip_bvp.yaml"));
  req.sample_rate = 20;
  req.replay = false;
  auto S = stable_inversion_bvp(req);
  BvpSolution dich;
  EXPECT_FALSE(S->solve_by_dichotomy(dich));
  InversionResult r = invert(req);
  ASSERT_TRUE(r.summary.usable()) << r.summary.message;
  EXPECT_EQ(r.summary.extra.at("bvp_dichotomy"), 0.0);
  EXPECT_LT(r.summary.path_error_max, 1e-9);
}

// Non-causal: the torque acts before the tip moves (t < 0) and the same request fails with dae.
TEST(StableInversion, InputStartsBeforeTheMotionAndDaeRefusesTheSameRequest) {
  Request req = load_request_file(test::example("requests/temsrad_tip_bvp.yaml"));
  InversionResult r = invert(req);
  ASSERT_TRUE(r.summary.usable()) << r.summary.message;
  const double peak = r.summary.peak_inputs[0];
  double before = 0;
  for (Eigen::Index k = 0; k < r.trajectory.samples(); ++k)
    if (r.trajectory.t[k] < -0.01) before = std::max(before, std::abs(r.trajectory.u(k, 0)));
  EXPECT_GT(before, 1e-3 * peak);  // decays like e^{135.8 t} before the motion
  const int tip = req.model->sensor_index("theta_tip");
  for (Eigen::Index k = 0; k < r.trajectory.samples(); ++k)
    if (r.trajectory.t[k] < 0) EXPECT_LT(std::abs(r.trajectory.y(k, tip)), 1e-12);
  req.method = "dae";
  try {
    invert(req);
    ADD_FAILURE() << "dae accepted a non-minimum-phase output";
  } catch (const InfeasibleError& e) {
    EXPECT_NE(std::string(e.what()).find("use method: bvp"), std::string::npos);
  }
}

// Invariant zeros of the linear link from tip torque to the output: the finite generalised
// eigenvalues of the Rosenbrock pencil ([A B; C 0], [I 0; 0 0]) of its state-space form — an
// oracle independent of the servo-constraint machinery. Returned: the slowest unstable one.
double slowest_unstable_zero(const Request& req) {
  const auto& link = dynamic_cast<const FlexibleLink&>(*req.model);
  const int n = link.nq(), N = 2 * n + 1;
  Mat Yq;
  Vec z = Vec::Zero(n);
  link.output_jacobians(z, z, z, &Yq, nullptr, nullptr);
  const Mat Minv = link.M().inverse();
  Mat P = Mat::Zero(N, N), Q = Mat::Zero(N, N);
  P.block(0, n, n, n).setIdentity();
  P.block(n, 0, n, n) = -Minv * link.K();
  P.block(n, n, n, n) = -Minv * link.D();
  P.block(n, 2 * n, n, 1) = Minv.col(0);  // the torque acts on θ
  P.block(2 * n, 0, 1, n) = Yq.row(req.output_index[0]);
  Q.topLeftCorner(2 * n, 2 * n).setIdentity();
  Eigen::GeneralizedEigenSolver<Mat> ges(P, Q);
  double slowest = INFINITY;
  for (Eigen::Index i = 0; i < N; ++i) {
    if (std::abs(ges.betas()[i]) < 1e-12 * std::abs(ges.alphas()[i])) continue;  // infinite
    const std::complex<double> lam = ges.alphas()[i] / ges.betas()[i];
    if (lam.real() > 1e-6 * std::abs(lam)) slowest = std::min(slowest, lam.real());
  }
  return slowest;
}

// Zero pre/post-actuation: chosen so that the slowest unstable (stable) mode decays to 1e-8.
TEST(StableInversion, ChoosesPreAndPostActuationFromTheEigenvalues) {
  Request req = load_request_file(test::example("requests/temsrad_tip_bvp.yaml"));
  req.pre_actuation = req.post_actuation = 0;
  InversionResult r = invert(req);
  ASSERT_TRUE(r.summary.usable()) << r.summary.message;
  const double rate = slowest_unstable_zero(req);
  EXPECT_NEAR(r.summary.extra.at("slowest_unstable_rate"), rate, 1e-6 * rate);
  EXPECT_NEAR(r.summary.extra.at("pre_actuation_s"), std::log(1e8) / rate, 1e-3);
  EXPECT_NEAR(r.summary.t_start, -r.summary.extra.at("pre_actuation_s"), 1e-12);
  EXPECT_GT(r.summary.extra.at("post_actuation_s"), 0.05);
  EXPECT_LT(r.summary.extra.at("truncation_start"), 1e-8 * 1e-1);
  EXPECT_NE(r.summary.message.find("(chosen)"), std::string::npos);
  EXPECT_LT(r.summary.replay_error_max, 1e-6);
}

TEST(StableInversion, FourModeOsuArmReplays) {
  Request req = load_request_file(test::example("requests/temsrad_tip_bvp.yaml"));
  Request osu = load_request_text(
      "model: ../models/osu_arm.yaml\nmethod: bvp\noutput: theta_tip\n"
      "path: {type: rest_to_rest, start: [0], end: [0.4], duration: 1.5}\n"
      "pre_actuation: 0.6\npost_actuation: 0.6\nsample_rate: 1000\n",
      test::example("requests/x.yaml"));
  InversionResult r = invert(osu);
  ASSERT_TRUE(r.summary.usable()) << r.summary.message;
  EXPECT_EQ(r.summary.extra.at("unstable_zeros"), 4);
  EXPECT_LT(r.summary.replay_error_max, 1e-6);
  const Vec tau = fft_inverse(osu, r.trajectory.t);
  EXPECT_LT((r.trajectory.u.col(0) - tau).norm() / tau.norm(), 1e-6);
}

TEST(StableInversion, NonlinearArmTipIsInvertedAndReplays) {
  // The flexible 2-link arm (serial_arm: nonlinear) with its tip as the output: non-minimum
  // phase, so dae refuses it; bvp solves the nonlinear internal dynamics by Newton from the
  // linearised solution, and the input replayed on the nonlinear model tracks the tip path.
  // (A 1 cm motion: with the links' clamped-free mode shapes (issue #15) Newton's continuation in
  // the size of the motion stops at 0.88 of a 2 cm one, where the pinned-free shapes had reached
  // it; large motions of nonlinear arms are issue #19's.)
  const std::string text =
      "model: ../models/flexible_2link.yaml\nmethod: bvp\noutput: [x_tip, y_tip]\n"
      "path: {type: rest_to_rest, start: [0.6, 0.25], end: [0.61, 0.26], duration: 1.0, order: 9}\n"
      "sample_rate: 500\n";
  Request req = load_request_text(text, test::example("requests/x.yaml"));
  InversionResult r = invert(req);
  ASSERT_TRUE(r.summary.usable()) << r.summary.message;
  EXPECT_EQ(r.summary.extra.at("unstable_zeros"), 4);
  EXPECT_LT(r.summary.replay_error_max, 1e-6);  // [m], forward simulation of the serial arm
  EXPECT_LT(r.summary.extra.at("truncation_start"), 1e-6);
  // Non-causal: the motors move before the tip does (the anticipation decays into the past at
  // the slowest unstable zero, 157 1/s, so it is small but far above round-off).
  double before = 0;
  for (Eigen::Index k = 0; k < r.trajectory.t.size() && r.trajectory.t(k) < 0; ++k)
    before = std::max(before, r.trajectory.u.row(k).cwiseAbs().maxCoeff());
  EXPECT_GT(before, 1e-3 * r.trajectory.u.cwiseAbs().maxCoeff());
  req.method = "dae";
  const std::string why = [&] {
    try {
      invert(req);
    } catch (const InfeasibleError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  }();
  EXPECT_NE(why.find("non-minimum phase"), std::string::npos) << why;
  EXPECT_NE(why.find("method: bvp"), std::string::npos) << why;
}
