// Two-point boundary value problems
//
//     y'(x) = f(x, y, p),   x in [a, b],   g(y(a), y(b), p) = 0,
//
// y in R^n, unknown parameters p in R^k, n + k boundary conditions. A general solver, not only
// for stable inversion.
//
// Method (Kierzenka & Shampine's bvp4c, as in scipy's solve_bvp): collocation with the cubic
// C¹ spline through the mesh values — the 3-stage Lobatto IIIA formula (Simpson), 4th order —
//
//     y_mid = (y_i + y_{i+1})/2 − h (f_{i+1} − f_i)/8,
//     0 = y_{i+1} − y_i − h (f_i + 4 f(x_mid, y_mid) + f_{i+1})/6,
//
// Newton on the block-bidiagonal system plus the boundary rows (banded LU for separated boundary
// conditions, sparse LU otherwise), with a backtracking
// line search; error control on the residual of the collocation polynomial, r(x) = S'(x) −
// f(x, S(x)) relative to 1 + |f|, whose RMS over each interval (5-point Lobatto quadrature) must
// be below `tol`; intervals above it get one new node (two if the residual exceeds 100·tol).
// Numerical failures are statuses, not exceptions (bad sizes throw std::invalid_argument, and
// exceptions from f, bc or `check` pass through).
#pragma once

#include <functional>
#include <string>

#include "solvers/numerics/types.hpp"

namespace flexinv {

struct BvpProblem {
  int n = 0;  ///< number of states
  int k = 0;  ///< number of unknown parameters
  /// f(x, y, p) -> out (n)
  std::function<void(double x, const double* y, const double* p, double* out)> f;
  /// g(ya, yb, p) -> out (n + k)
  std::function<void(const double* ya, const double* yb, const double* p, double* out)> bc;
  /// Optional exact Jacobians of f: dfdy (n × n), dfdp (n × k), column-major; without them
  /// central differences are used.
  std::function<void(double x, const double* y, const double* p, double* dfdy, double* dfdp)> jac;
  /// Optional f for the residual estimate that selects the mesh only (between an interval's
  /// nodes and midpoint), computed to a small fraction of tol rather than to round-off; empty: f.
  std::function<void(double x, const double* y, const double* p, double* out)> f_estimate;
};

enum class BvpStatus { converged = 0, mesh_limit = 1, singular_jacobian = 2, newton_failure = 3 };
const char* bvp_status_name(BvpStatus s);

struct BvpOptions {
  double tol = 1e-3;  ///< RMS of the relative collocation residual per interval
  double bc_tol = 0;  ///< max |g|; 0: tol
  int max_nodes = 10000;
  int max_newton = 30;  ///< Newton iterations per mesh
  /// Called before every Newton iteration and every trial step of its line search (each a
  /// sweep of f or of its Jacobian over the mesh; e.g. to throw on cancellation); may be empty.
  std::function<void()> check;
};

struct BvpSolution {
  BvpStatus status = BvpStatus::newton_failure;
  std::string message;
  Vec x;              ///< mesh (m nodes)
  Mat y, yp;          ///< n × m values and derivatives f at the nodes
  Vec p;              ///< parameters
  Vec rms_residuals;  ///< per interval
  double bc_residual = 0;
  int newton_iterations = 0, mesh_refinements = 0;
  bool ok() const { return status == BvpStatus::converged; }
  /// C¹ cubic interpolant (exact collocation solution) at x in [x_0, x_{m-1}].
  Vec eval(double x) const;
};

/// Solves from the initial mesh x0 (increasing, at least 2 nodes) and guess y0 (n × m), p0 (k).
BvpSolution solve_bvp(const BvpProblem& prob, const Vec& x0, const Mat& y0, const Vec& p0,
                      const BvpOptions& opt = {});

/// Natural-parameter continuation: solves family(λ) for λ from lambda0 to lambda1 in `steps`
/// geometric (or linear, if either is <= 0) steps, each started from the previous solution;
/// a failed step is halved (at most 8 times in a row). Returns the solution at lambda1, or, if
/// continuation stopped, the last converged one with the failure's status and a message saying
/// at which λ it stopped.
BvpSolution solve_bvp_continuation(const std::function<BvpProblem(double lambda)>& family,
                                   double lambda0, double lambda1, int steps, const Vec& x0,
                                   const Mat& y0, const Vec& p0, const BvpOptions& opt = {});

}  // namespace flexinv
