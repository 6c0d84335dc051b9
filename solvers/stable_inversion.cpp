#include "solvers/stable_inversion.hpp"

#include <Eigen/Eigenvalues>
#include <cmath>
#include <map>
#include <sstream>

#include "problems/errors.hpp"
#include "solvers/bvp.hpp"
#include "solvers/dae.hpp"

namespace flexinv {

namespace {

// Rows of V⁻¹ for the eigenvalues on one side of the imaginary axis, as real rows (real and
// imaginary part of a complex pair's row). Throws for eigenvalues on the axis.
Mat side_rows(const Mat& A, bool stable, const std::string& where, int* count_other,
              double* slowest) {
  Eigen::EigenSolver<Mat> es(A);
  const Eigen::VectorXcd lam = es.eigenvalues();
  const Eigen::MatrixXcd W = es.eigenvectors().inverse();
  double rho = 0;
  for (Eigen::Index i = 0; i < lam.size(); ++i) rho = std::max(rho, std::abs(lam[i]));
  std::vector<Eigen::RowVectorXd> rows;
  *count_other = 0;
  *slowest = INFINITY;
  for (Eigen::Index i = 0; i < lam.size(); ++i) {
    const double re = lam[i].real();
    if (std::abs(re) <= 1e-9 * std::max(rho, 1.0)) {
      std::ostringstream os;
      os.precision(5);
      os << "the zero dynamics at the " << where << " have an eigenvalue on the imaginary axis ("
         << lam[i].real() << (lam[i].imag() < 0 ? " - " : " + ") << std::abs(lam[i].imag())
         << "i 1/s): stable inversion needs them hyperbolic (give the modes damping)";
      throw InfeasibleError(os.str());
    }
    if ((re < 0) != stable) {
      ++*count_other;
      continue;
    }
    *slowest = std::min(*slowest, std::abs(re));
    if (std::abs(lam[i].imag()) <= 1e-12 * std::abs(lam[i])) {
      rows.push_back(W.row(i).real());
    } else if (lam[i].imag() > 0) {
      rows.push_back(W.row(i).real());
      rows.push_back(W.row(i).imag());
    }
  }
  Mat R(static_cast<Eigen::Index>(rows.size()), A.cols());
  for (size_t r = 0; r < rows.size(); ++r) R.row(static_cast<Eigen::Index>(r)) = rows[r];
  return R;
}

double round_up(double T, double rate) { return std::ceil(T * rate - 1e-9) / rate; }

}  // namespace

InversionResult invert_bvp(const Request& req_in, const SolveControl& control) {
  const Model& M = *req_in.model;
  const int n = M.nq();
  const double T = req_in.path->duration();
  // Zero dynamics at the rest before the motion and at the rest after it.
  if (!M.is_linear())
    throw InfeasibleError(
        "method bvp: " + M.name() + " (" + M.type() + ") has nonlinear equations of motion; this "
        "build's stable inversion solves models with linear ones (flexible_link, spring_chain) — "
        "for a nonlinear arm use rigid, or dae if the output is minimum phase");
  DaeInverse inv(req_in.model, req_in.output_index, req_in.path, 0.0, req_in.origin);
  const std::vector<int>& Nd = inv.differential();
  const int d = static_cast<int>(Nd.size());
  if (d == 0) {  // a flat output has no internal dynamics: the causal inverse is the only one
    Request r = req_in;
    r.method = "dae";
    InversionResult res = invert_dae(r, control);
    res.summary.method = "bvp";
    return res;
  }
  DaeInverse end(req_in.model, req_in.output_index, req_in.path, T, req_in.origin);
  if (end.differential() != Nd)
    throw SolverError("bvp: the partition of the state into internal and algebraic parts "
                      "differs between the start and the end of the path");
  auto side = [](const Mat& A, bool stable, const std::string& where) {
    int other = 0;
    double slowest = INFINITY;
    Mat R = side_rows(A, stable, where, &other, &slowest);
    return std::pair<Mat, double>(R, slowest);
  };
  const auto [Ws, slow_s0] = side(inv.zero_dynamics_matrix(), true, "start");
  const auto [Us, slow_u] = side(inv.zero_dynamics_matrix(), false, "start");
  const auto [Wu, slow_u1] = side(end.zero_dynamics_matrix(), false, "end");
  const auto [Ss, slow_s] = side(end.zero_dynamics_matrix(), true, "end");
  const int n_unstable0 = static_cast<int>(Us.rows());
  if (Ws.rows() + Wu.rows() != d)
    throw SolverError("bvp: " + std::to_string(Ws.rows()) + " stable directions at the start and " +
                      std::to_string(Wu.rows()) + " unstable ones at the end do not add up to the " +
                      std::to_string(d) + " internal states (the zero dynamics change type along "
                      "the path)");
  // Pre/post-actuation: given, or long enough for the slowest mode to decay to 1e-8.
  Request req = req_in;
  const double decay = std::log(1e8);
  const bool auto_pre = req.pre_actuation == 0 && std::isfinite(slow_u);
  const bool auto_post = req.post_actuation == 0 && std::isfinite(slow_s);
  if (auto_pre) req.pre_actuation = round_up(decay / slow_u, req.sample_rate);
  if (auto_post) req.post_actuation = round_up(decay / slow_s, req.sample_rate);
  const Eigen::Index N = req.samples();
  const double t0 = req.t_start(), t1 = t0 + static_cast<double>(N - 1) / req.sample_rate;

  Vec xr0(d), xr1(d);
  for (int j = 0; j < d; ++j) xr0[j] = inv.x0()[Nd[j]], xr1[j] = end.x0()[Nd[j]];

  // Initial mesh at 100 Hz (at least 11 nodes), guess: the rest values, blended over the motion.
  const int m0 = std::max(11, static_cast<int>(std::ceil((t1 - t0) * 100)) + 1);
  Vec x0 = Vec::LinSpaced(m0, t0, t1);
  Mat y0(d, m0);
  for (int i = 0; i < m0; ++i) {
    const double s = std::clamp(x0[i] / T, 0.0, 1.0);
    y0.col(i) = (1 - s) * xr0 + s * xr1;
  }
  // The internal dynamics are affine (linear model): ẋ_N = A (x_N − x_N,rest) + g(t), with A the
  // zero-dynamics matrix and g(t) = ẋ_N at the rest values, i.e. x_S and u from the algebraic
  // equations (exact in one Newton step) and ẋ_N from the equations of motion.
  DaeInverse::Work work;
  const Mat& A_lin = inv.zero_dynamics_matrix();
  std::map<double, Vec> forcing;  // g(t) by time: the solver asks again after every refinement
  auto g_of = [&](double t) -> const Vec& {
    auto it = forcing.find(t);
    if (it != forcing.end()) return it->second;
    Vec x = inv.x0(), u = inv.u0();
    inv.solve_algebraic(t, x, u, work);
    const Vec a = M.accelerations(t, x.head(n), x.tail(n), u);
    Vec g(d);
    for (int j = 0; j < d; ++j) g[j] = Nd[j] < n ? x[n + Nd[j]] : a[Nd[j] - n];
    return forcing.emplace(t, g).first->second;
  };
  BvpProblem P;
  P.n = d;
  P.f = [&](double t, const double* y, const double*, double* out) {
    Eigen::Map<Vec>(out, d) = A_lin * (Eigen::Map<const Vec>(y, d) - xr0) + g_of(t);
  };
  P.jac = [&](double, const double*, const double*, double* dfdy, double*) {
    Eigen::Map<Mat>(dfdy, d, d) = A_lin;
  };
  P.bc = [&](const double* ya, const double* yb, const double*, double* out) {
    Eigen::Map<Vec> g(out, d);
    g.head(Ws.rows()) = Ws * (Eigen::Map<const Vec>(ya, d) - xr0);
    g.tail(Wu.rows()) = Wu * (Eigen::Map<const Vec>(yb, d) - xr1);
  };
  BvpOptions opt;
  opt.tol = 1e-7;
  opt.max_nodes = 500000;
  control.report("bvp", 0.0);
  BvpSolution sol = solve_bvp(P, x0, y0, Vec(), opt);
  control.check();

  if (!sol.ok())
    throw SolverError(std::string("bvp: the boundary value problem was not solved (") +
                      bvp_status_name(sol.status) + "): " + sol.message);

  // The grid: internal state from the collocation solution, the rest from the constraints.
  ServoGrid grid(req, inv, "bvp");
  Vec x = inv.x0(), u = inv.u0();
  for (Eigen::Index k = 0; k < N; ++k) {
    if (k % 256 == 0) {
      control.check();
      control.report("bvp", 0.5 + 0.5 * static_cast<double>(k) / static_cast<double>(N));
    }
    const double t = t0 + static_cast<double>(k) / req.sample_rate;
    Vec xn = sol.eval(t);
    for (int j = 0; j < d; ++j) x[Nd[j]] = xn[j];
    grid.record(k, t, x, u);
  }
  InversionResult res = grid.finish(control);
  Summary& s = res.summary;
  s.extra["pre_actuation_s"] = req.pre_actuation;
  s.extra["post_actuation_s"] = req.post_actuation;
  s.extra["truncation_start"] = (sol.y.col(0) - xr0).cwiseAbs().maxCoeff();
  s.extra["truncation_end"] = (sol.y.col(sol.y.cols() - 1) - xr1).cwiseAbs().maxCoeff();
  s.extra["bvp_nodes"] = static_cast<double>(sol.x.size());
  s.extra["bvp_newton_iterations"] = sol.newton_iterations;
  s.extra["unstable_zeros"] = n_unstable0;
  s.extra["slowest_unstable_rate"] = slow_u;
  std::ostringstream os;
  os.precision(4);
  os << "stable inversion: " << n_unstable0 << " unstable zero" << (n_unstable0 == 1 ? "" : "s")
     << " (slowest " << slow_u << " 1/s); pre-actuation " << req.pre_actuation << " s"
     << (auto_pre ? " (chosen)" : "") << ", post-actuation " << req.post_actuation << " s"
     << (auto_post ? " (chosen)" : "");
  s.message = s.message.empty() ? os.str() : s.message + "; " + os.str();
  return res;
}

}  // namespace flexinv
