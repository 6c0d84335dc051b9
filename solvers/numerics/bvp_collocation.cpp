#include "solvers/numerics/bvp_collocation.hpp"

#include <Eigen/Sparse>
#include <Eigen/SparseLU>
#include <algorithm>
#include <cmath>
#include <sstream>
#include <vector>

#include "solvers/numerics/banded_lu.hpp"
#include "solvers/numerics/hermite.hpp"

namespace flexinv {

const char* bvp_status_name(BvpStatus s) {
  switch (s) {
    case BvpStatus::converged:
      return "converged";
    case BvpStatus::mesh_limit:
      return "mesh limit reached";
    case BvpStatus::singular_jacobian:
      return "singular Jacobian";
    case BvpStatus::newton_failure:
      return "Newton iteration failed";
  }
  return "unknown";
}

namespace {

using SpMat = Eigen::SparseMatrix<double>;

class Collocation {
 public:
  Collocation(const BvpProblem& P, const Vec& x) : P_(P), x_(x), m_(static_cast<int>(x.size())) {}

  Vec f(double x, const Vec& y, const Vec& p) const {
    Vec out(P_.n);
    P_.f(x, y.data(), p.data(), out.data());
    return out;
  }
  /// f into existing storage (the hot loops: no allocation).
  template <class Out>
  void f_into(double x, const double* y, const Vec& p, Out&& out) const {
    P_.f(x, y, p.data(), out.data());
  }
  void jac(double x, const Vec& y, const Vec& p, Mat& A, Mat& B) const {
    const int n = P_.n, k = P_.k;
    A.resize(n, n);
    B.resize(n, k);
    if (P_.jac) {
      P_.jac(x, y.data(), p.data(), A.data(), B.data());
      return;
    }
    for (int j = 0; j < n + k; ++j) {  // central differences
      Vec yp = y, ym = y, pp = p, pm = p;
      double h;
      if (j < n) {
        h = 6e-6 * (1 + std::abs(y[j]));
        yp[j] += h, ym[j] -= h;
      } else {
        h = 6e-6 * (1 + std::abs(p[j - n]));
        pp[j - n] += h, pm[j - n] -= h;
      }
      Vec d = (f(x, yp, pp) - f(x, ym, pm)) / (2 * h);
      (j < n ? A.col(j) : B.col(j - n)) = d;
    }
  }

  /// Residual [collocation; bc] and the node/midpoint values it used.
  Vec residual(const Mat& Y, const Vec& p, Mat& F, Mat& Ymid) const {
    const int n = P_.n, k = P_.k, m = m_;
    F.resize(n, m);
    for (int i = 0; i < m; ++i) f_into(x_[i], Y.col(i).data(), p, F.col(i));
    Ymid.resize(n, m - 1);
    Vec R(n * m + k);
    Vec fm(n);
    for (int i = 0; i + 1 < m; ++i) {
      const double h = x_[i + 1] - x_[i];
      Ymid.col(i) = 0.5 * (Y.col(i) + Y.col(i + 1)) - h / 8 * (F.col(i + 1) - F.col(i));
      f_into(x_[i] + h / 2, Ymid.col(i).data(), p, fm);
      R.segment(n * i, n) = Y.col(i + 1) - Y.col(i) - h / 6 * (F.col(i) + 4 * fm + F.col(i + 1));
    }
    Vec g(n + k);
    P_.bc(Y.col(0).data(), Y.col(m - 1).data(), p.data(), g.data());
    R.tail(n + k) = g;
    return R;
  }

  std::vector<Eigen::Triplet<double>> jacobian(const Mat& Y, const Vec& p, const Mat& Ymid) const {
    const int n = P_.n, k = P_.k, m = m_;
    std::vector<Eigen::Triplet<double>> T;
    T.reserve(static_cast<size_t>(2 * n * n * (m - 1) + n * k * m + (n + k) * (2 * n + k)));
    std::vector<Mat> A(m), B(m);
    for (int i = 0; i < m; ++i) jac(x_[i], Y.col(i), p, A[i], B[i]);
    const Mat I = Mat::Identity(n, n);
    auto put = [&](int r0, int c0, const Mat& M) {
      for (int c = 0; c < M.cols(); ++c)
        for (int r = 0; r < M.rows(); ++r)
          if (M(r, c) != 0.0) T.emplace_back(r0 + r, c0 + c, M(r, c));
    };
    Mat Am, Bm, L(n, n), Rb(n, n);
    for (int i = 0; i + 1 < m; ++i) {
      const double h = x_[i + 1] - x_[i];
      jac(x_[i] + h / 2, Ymid.col(i), p, Am, Bm);
      L.noalias() = -I - h / 6 * A[i];
      L.noalias() -= (4 * h / 6) * Am * (0.5 * I + h / 8 * A[i]);
      Rb.noalias() = I - h / 6 * A[i + 1];
      Rb.noalias() -= (4 * h / 6) * Am * (0.5 * I - h / 8 * A[i + 1]);
      put(n * i, n * i, L);
      put(n * i, n * (i + 1), Rb);
      if (k > 0) {
        Mat dmid_dp = -h / 8 * (B[i + 1] - B[i]);
        put(n * i, n * m, -h / 6 * (B[i] + B[i + 1] + 4 * (Bm + Am * dmid_dp)));
      }
    }
    // Boundary rows by central differences of g.
    const int nb = n + k, r0 = n * (m - 1);
    Vec ya = Y.col(0), yb = Y.col(m - 1), pv = p;
    auto g = [&](const Vec& a, const Vec& b, const Vec& q) {
      Vec out(nb);
      P_.bc(a.data(), b.data(), q.data(), out.data());
      return out;
    };
    for (int j = 0; j < 2 * n + k; ++j) {
      Vec a1 = ya, a2 = ya, b1 = yb, b2 = yb, q1 = pv, q2 = pv;
      double& v1 = j < n ? a1[j] : (j < 2 * n ? b1[j - n] : q1[j - 2 * n]);
      double& v2 = j < n ? a2[j] : (j < 2 * n ? b2[j - n] : q2[j - 2 * n]);
      const double h = 6e-6 * (1 + std::abs(v1));
      v1 += h;
      v2 -= h;
      Vec d = (g(a1, b1, q1) - g(a2, b2, q2)) / (2 * h);
      const int col = j < n ? j : (j < 2 * n ? n * (m - 1) + (j - n) : n * m + (j - 2 * n));
      for (int r = 0; r < nb; ++r)
        if (d[r] != 0.0) T.emplace_back(r0 + r, col, d[r]);
    }
    return T;
  }

  /// RMS of the relative collocation residual on each interval.
  /// Ymid: the nodes' cubic at the midpoints, as residual() computed it (the same rounding:
  /// its f there is the one residual() evaluated).
  Vec rms_residuals(const Mat& Y, const Mat& F, const Mat& Ymid, const Vec& p) const {
    const int m = m_;
    Vec rms(m - 1);
    const double s1 = 0.5 - 0.5 * std::sqrt(3.0 / 7.0), s2 = 0.5 + 0.5 * std::sqrt(3.0 / 7.0);
    Vec y, yp, fx(P_.n);
    for (int i = 0; i + 1 < m; ++i) {
      const double h = x_[i + 1] - x_[i];
      double acc = 0;
      for (auto [s, w] :
           {std::pair{s1, 49.0 / 90}, std::pair{0.5, 32.0 / 45}, std::pair{s2, 49.0 / 90}}) {
        cubic_hermite(Y.col(i), F.col(i), Y.col(i + 1), F.col(i + 1), h, s, y, &yp);
        if (s == 0.5) {
          y = Ymid.col(i);
          f_into(x_[i] + s * h, y.data(), p, fx);
        } else if (P_.f_estimate) {
          P_.f_estimate(x_[i] + s * h, y.data(), p.data(), fx.data());
        } else {
          f_into(x_[i] + s * h, y.data(), p, fx);
        }
        Vec r = (yp - fx).cwiseQuotient((1.0 + fx.cwiseAbs().array()).matrix());
        acc += w * r.squaredNorm();
      }
      rms[i] = std::sqrt(0.5 * acc);
    }
    return rms;
  }

 private:
  const BvpProblem& P_;
  const Vec& x_;
  int m_;
};

double scaled_max(const Vec& d, const Vec& z) {
  double s = 0;
  for (Eigen::Index i = 0; i < d.size(); ++i)
    s = std::max(s, std::abs(d[i]) / (1 + std::abs(z[i])));
  return s;
}

// Damped Newton on one mesh (affine-invariant test: the simplified Newton step at the trial point
// must be shorter than the full step). Returns the status; Y, p updated in place.
BvpStatus newton(const BvpProblem& P, const Vec& x, Mat& Y, Vec& p, const BvpOptions& opt,
                 int& iterations, std::string& why) {
  const int n = P.n, k = P.k, m = static_cast<int>(x.size()), N = n * m + k;
  Collocation C(P, x);
  auto pack = [&](const Mat& Yv, const Vec& pv) {
    Vec z(N);
    z.head(n * m) = Eigen::Map<const Vec>(Yv.data(), n * m);
    z.tail(k) = pv;
    return z;
  };
  auto unpack = [&](const Vec& z, Mat& Yv, Vec& pv) {
    Yv = Eigen::Map<const Mat>(z.data(), n, m);
    pv = z.tail(k);
  };
  const double step_tol = std::max(1e-3 * opt.tol, 1e-13);
  Vec z = pack(Y, p);
  Mat F, Ymid;
  Vec R = C.residual(Y, p, F, Ymid);
  // Linear solver: banded LU when the boundary conditions are separated (no parameters, every
  // condition on one end only), else a general sparse LU.
  Eigen::SparseLU<SpMat> lu;
  BandedLU band;
  std::vector<int> perm;
  bool banded = false;
  int kl = 0, ku = 0;
  auto solve = [&](const Vec& b) -> Vec { return banded ? band.solve(b, perm) : Vec(lu.solve(b)); };
  for (int it = 0; it < opt.max_newton; ++it) {
    if (opt.check) opt.check();
    ++iterations;
    std::vector<Eigen::Triplet<double>> T = C.jacobian(Y, p, Ymid);
    if (it == 0) {
      // Classify the boundary rows by the ends they touch.
      const int r0 = n * (m - 1), nb = n + k;
      std::vector<int> side(nb, 0);  // 1: start only, 2: end only, 3: both
      for (const auto& e : T)
        if (e.row() >= r0 && e.value() != 0.0)
          side[e.row() - r0] |=
              e.col() < n ? 1 : (e.col() >= n * (m - 1) && e.col() < n * m ? 2 : 3);
      banded = k == 0;
      int starts = 0;
      for (int r = 0; r < nb; ++r) {
        banded = banded && (side[r] == 1 || side[r] == 2);
        starts += side[r] == 1;
      }
      if (banded) {
        perm.assign(N, 0);
        int next = 0;
        for (int r = 0; r < nb; ++r)
          if (side[r] == 1) perm[r0 + r] = next++;
        for (int r = 0; r < r0; ++r) perm[r] = next++;
        for (int r = 0; r < nb; ++r)
          if (side[r] == 2) perm[r0 + r] = next++;
        kl = starts + n - 1;
        ku = std::max(2 * n - 1 - starts, n - 1);
        for (const auto& e : T) {  // the actual bandwidths
          kl = std::max(kl, perm[e.row()] - e.col());
          ku = std::max(ku, e.col() - perm[e.row()]);
        }
      }
    }
    if (banded)  // an entry outside the band (a derivative that was 0 at the first guess)
      for (const auto& e : T)
        if (perm[e.row()] - e.col() > kl || e.col() - perm[e.row()] > ku) {
          banded = false;
          break;
        }
    bool factored;
    if (banded) {
      factored = band.factor(T, perm, N, kl, ku);
    } else {
      SpMat J(N, N);
      J.setFromTriplets(T.begin(), T.end());
      J.makeCompressed();
      lu.analyzePattern(J);
      lu.factorize(J);
      factored = lu.info() == Eigen::Success;
    }
    if (!factored) {
      why = "the collocation Jacobian is singular (no isolated solution, or a bad guess)";
      return BvpStatus::singular_jacobian;
    }
    Vec d = -solve(R);
    if (!d.allFinite()) {
      why = "the collocation Jacobian is singular";
      return BvpStatus::singular_jacobian;
    }
    const double dn = scaled_max(d, z);
    double alpha = 1.0;
    bool accepted = false;
    Vec zt, Rt, dt;
    double dtn = 0;
    for (int ls = 0; ls < 8; ++ls, alpha *= 0.5) {
      if (opt.check) opt.check();  // each trial is a sweep of f over the mesh
      zt = z + alpha * d;
      unpack(zt, Y, p);
      Rt = C.residual(Y, p, F, Ymid);
      if (!Rt.allFinite()) continue;
      dt = -solve(Rt);
      dtn = scaled_max(dt, zt);
      // Accept when the simplified Newton step shrinks (affine invariant) or, failing that, the
      // residual does (strongly nonlinear boundary conditions, where the old Jacobian is poor).
      if (dtn <= (1 - alpha / 4) * dn || dn <= step_tol ||
          Rt.norm() <= (1 - alpha / 4) * R.norm()) {
        accepted = true;
        break;
      }
    }
    if (!accepted) {
      unpack(z, Y, p);
      why = "Newton's method does not converge from this guess (try continuation)";
      return BvpStatus::newton_failure;
    }
    z = zt;
    R = Rt;
    // Converged when the full step was small, or the next (simplified) step is: for a linear
    // problem the first full step is exact and the second is at round-off. That simplified step
    // is taken too (its residual is the caller's next evaluation): with a Jacobian that is not
    // the exact one at the last iterate (a problem that keeps its Jacobians while the state
    // barely moves) the error left is then below dtn by the contraction, not about dtn.
    if (alpha == 1.0 && (dn <= step_tol || dtn <= step_tol)) {
      unpack(zt + dt, Y, p);
      return BvpStatus::converged;
    }
  }
  unpack(z, Y, p);
  why = "Newton's method did not converge in " + std::to_string(opt.max_newton) + " iterations";
  return BvpStatus::newton_failure;
}

}  // namespace

Vec BvpSolution::eval(double xq) const {
  const Eigen::Index m = x.size();
  Eigen::Index i = std::upper_bound(x.data(), x.data() + m, xq) - x.data() - 1;
  i = std::clamp<Eigen::Index>(i, 0, m - 2);
  const double h = x[i + 1] - x[i];
  Vec yv;
  cubic_hermite(y.col(i), yp.col(i), y.col(i + 1), yp.col(i + 1), h, (xq - x[i]) / h, yv);
  return yv;
}

namespace {
BvpSolution solve_bvp_impl(const BvpProblem& P, const Vec& x0, const Mat& y0, const Vec& p0,
                           const BvpOptions& opt);
}

BvpSolution solve_bvp(const BvpProblem& P, const Vec& x0, const Mat& y0, const Vec& p0,
                      const BvpOptions& opt) {
  struct Release {
    ~Release() { BandedLU::release_large(); }
  } release;
  return solve_bvp_impl(P, x0, y0, p0, opt);
}

namespace {
BvpSolution solve_bvp_impl(const BvpProblem& P, const Vec& x0, const Mat& y0, const Vec& p0,
                           const BvpOptions& opt) {
  BvpSolution sol;
  if (P.n < 1 || P.k < 0 || !P.f || !P.bc)
    throw std::invalid_argument("solve_bvp: the problem needs n >= 1, f and bc");
  if (x0.size() < 2 || y0.rows() != P.n || y0.cols() != x0.size() || p0.size() != P.k)
    throw std::invalid_argument("solve_bvp: initial mesh and guess have inconsistent sizes");
  for (Eigen::Index i = 0; i + 1 < x0.size(); ++i)
    if (!(x0[i + 1] > x0[i])) throw std::invalid_argument("solve_bvp: mesh must increase");
  const double bc_tol = opt.bc_tol > 0 ? opt.bc_tol : opt.tol;
  Vec x = x0;
  Mat Y = y0;
  Vec p = p0;
  double best = INFINITY;
  int stalled = 0;
  for (int refinement = 0;; ++refinement) {
    std::string why;
    if (opt.check) opt.check();
    BvpStatus st = newton(P, x, Y, p, opt, sol.newton_iterations, why);
    Collocation C(P, x);
    Mat F, Ymid;
    Vec R = C.residual(Y, p, F, Ymid);
    sol.x = x;
    sol.y = Y;
    sol.yp = F;
    sol.p = p;
    sol.bc_residual = R.tail(P.n + P.k).cwiseAbs().maxCoeff();
    sol.mesh_refinements = refinement;
    if (st != BvpStatus::converged) {
      sol.status = st;
      sol.message = why + " (mesh of " + std::to_string(x.size()) + " nodes)";
      sol.rms_residuals = C.rms_residuals(Y, F, Ymid, p);
      return sol;
    }
    Vec rms = C.rms_residuals(Y, F, Ymid, p);
    sol.rms_residuals = rms;
    if (rms.maxCoeff() <= opt.tol && sol.bc_residual <= bc_tol) {
      sol.status = BvpStatus::converged;
      return sol;
    }
    // Refinement that no longer lowers the residual: the right-hand side is at its round-off
    // (its noise divided by ever smaller intervals grows) — stop instead of exhausting the mesh.
    if (rms.maxCoeff() < 0.5 * best)
      best = rms.maxCoeff(), stalled = 0;
    else if (++stalled >= 4) {
      sol.status = BvpStatus::mesh_limit;
      std::ostringstream os;
      os.precision(3);
      os << "the residual stagnates at " << best << " > tol " << opt.tol << " (" << x.size()
         << " nodes): the right-hand side is not accurate enough for this tolerance";
      sol.message = os.str();
      return sol;
    }
    // Refine: one node in intervals above tol, two above 100·tol.
    std::vector<double> xs;
    std::vector<Vec> ys;
    Vec yv;
    for (Eigen::Index i = 0; i + 1 < x.size(); ++i) {
      xs.push_back(x[i]);
      ys.push_back(Y.col(i));
      const double h = x[i + 1] - x[i];
      const int add = rms[i] > 100 * opt.tol ? 2 : (rms[i] > opt.tol ? 1 : 0);
      for (int a = 1; a <= add; ++a) {
        const double s = static_cast<double>(a) / (add + 1);
        cubic_hermite(Y.col(i), F.col(i), Y.col(i + 1), F.col(i + 1), h, s, yv);
        xs.push_back(x[i] + s * h);
        ys.push_back(yv);
      }
    }
    xs.push_back(x[x.size() - 1]);
    ys.push_back(Y.col(x.size() - 1));
    if (xs.size() == static_cast<size_t>(x.size())) {  // every interval passes: only g fails
      sol.status = BvpStatus::newton_failure;
      std::ostringstream os;
      os.precision(3);
      os << "the boundary conditions are met only to " << sol.bc_residual << " > bc_tol " << bc_tol;
      sol.message = os.str();
      return sol;
    }
    if (static_cast<int>(xs.size()) > opt.max_nodes) {
      sol.status = BvpStatus::mesh_limit;
      std::ostringstream os;
      os.precision(3);
      os << "the mesh would exceed " << opt.max_nodes << " nodes; largest relative residual "
         << rms.maxCoeff() << " > tol " << opt.tol;
      sol.message = os.str();
      return sol;
    }
    x = Eigen::Map<const Vec>(xs.data(), static_cast<Eigen::Index>(xs.size()));
    Y.resize(P.n, x.size());
    for (size_t i = 0; i < ys.size(); ++i) Y.col(static_cast<Eigen::Index>(i)) = ys[i];
  }
}

}  // namespace

BvpSolution solve_bvp_continuation(const std::function<BvpProblem(double)>& family, double lambda0,
                                   double lambda1, int steps, const Vec& x0, const Mat& y0,
                                   const Vec& p0, const BvpOptions& opt) {
  const bool geometric = lambda0 > 0 && lambda1 > 0;
  auto between = [&](double a, double b, double s) {
    return geometric ? a * std::pow(b / a, s) : a + (b - a) * s;
  };
  BvpSolution sol = solve_bvp(family(lambda0), x0, y0, p0, opt);
  if (!sol.ok()) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "continuation failed at its start λ = %g: ", lambda0);
    sol.message = buf + sol.message;
    return sol;
  }
  double lam = lambda0;
  steps = std::max(steps, 1);
  for (int s = 1; s <= steps; ++s) {
    const double target = between(lambda0, lambda1, static_cast<double>(s) / steps);
    double frac = 1.0;
    int halvings = 0;
    while (true) {
      const double next = between(lam, target, frac);
      BvpSolution trial = solve_bvp(family(next), sol.x, sol.y, sol.p, opt);
      if (trial.ok()) {
        sol = std::move(trial);
        lam = next;
        halvings = 0;
        if (frac == 1.0) break;
        frac = 1.0;  // try the rest of the way to the target
        continue;
      }
      if (++halvings > 8) {
        char buf[96];
        std::snprintf(buf, sizeof buf, "continuation stopped at λ = %g (could not reach %g): ", lam,
                      next);
        sol.status = trial.status;  // the last converged solution, flagged with the failure
        sol.message = buf + trial.message;
        return sol;
      }
      frac *= 0.5;
    }
  }
  return sol;
}

}  // namespace flexinv
