// A sparse nonlinear program and its solution by Ipopt (interior point, MUMPS):
//
//     min f(x)   subject to   g_l <= g(x) <= g_u,   x_l <= x <= x_u,
//
// with the Jacobian of g in triplet form (structure fixed once) and, where the problem gives it,
// the Hessian of the Lagrangian σ ∇²f + Σ λ_i ∇²g_i (lower triangle, triplets); without it Ipopt
// approximates it (limited-memory quasi-Newton). This file knows no model: the transcription of
// `method: optimal` (transcription.hpp) is one such problem. Ipopt is only included by
// nlp_ipopt.cpp.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "problems/model.hpp"

namespace flexinv {

class SparseNlp {
 public:
  virtual ~SparseNlp() = default;
  virtual int variables() const = 0;
  virtual int constraints() const = 0;
  virtual void bounds(Vec& x_l, Vec& x_u, Vec& g_l, Vec& g_u) const = 0;
  virtual void start(Vec& x) const = 0;
  virtual double objective(const Vec& x) const = 0;
  virtual void gradient(const Vec& x, Vec& grad) const = 0;
  virtual void constraint_values(const Vec& x, Vec& g) const = 0;
  /// The Jacobian's nonzeros (row, column), fixed for the problem.
  virtual void jacobian_structure(std::vector<int>& rows, std::vector<int>& cols) const = 0;
  /// Its values, in the order of the structure.
  virtual void jacobian_values(const Vec& x, double* values) const = 0;
  /// True if g is affine and f quadratic (a QP): Ipopt then evaluates the Jacobian and the
  /// Hessian once.
  virtual bool is_qp() const { return false; }
  /// Ipopt's obj_scaling_factor (the objective as Ipopt sees it is this times f).
  virtual double objective_scaling() const { return 1; }
  /// Whether hessian_* are implemented (exact second derivatives).
  virtual bool has_hessian() const { return false; }
  /// Lower-triangle nonzeros (row >= column) of the Hessian of the Lagrangian.
  virtual void hessian_structure(std::vector<int>& /*rows*/, std::vector<int>& /*cols*/) const {}
  /// σ ∇²f(x) + Σ λ_i ∇²g_i(x), in the order of the structure.
  virtual void hessian_values(const Vec& /*x*/, double /*sigma*/, const Vec& /*lambda*/,
                              double* /*values*/) const {}
};

struct NlpOptions {
  double tol = 1e-10;             ///< Ipopt's tol (scaled NLP error)
  double constraint_tol = 1e-10;  ///< constr_viol_tol (absolute)
  int max_iterations = 500;
  double max_cpu_time = 1e6;  ///< [s]
  /// Where Ipopt's iteration log goes, line by line (print level 5); none: no log.
  std::function<void(const std::string&)> log;
  /// Ipopt's derivative test ("first-order" or "second-order"), or "" for none; its report goes
  /// to `derivative_test_log` (a file) when set.
  std::string derivative_test;
  std::string derivative_test_log;
  /// Called once per iteration with (iteration, objective, constraint violation); returning
  /// false stops the solve (Ipopt's user-requested stop).
  std::function<bool(int, double, double)> iteration;
};

/// How the solve ended, as the Summary reports it.
struct NlpResult {
  enum class Status {
    converged,           ///< Ipopt: Solve_Succeeded
    acceptable,          ///< Solved_To_Acceptable_Level
    infeasible,          ///< Infeasible_Problem_Detected (locally infeasible)
    iteration_limit,     ///< Maximum_Iterations_Exceeded / CPU time
    restoration_failed,  ///< the restoration phase failed
    stopped,             ///< the iteration callback said stop
    failed,              ///< any other status (the message says which)
  } status = Status::failed;
  std::string message;  ///< Ipopt's status name and what it means
  int iterations = 0;
  double objective = 0;
  double constraint_violation = 0;  ///< max |g − bounds| at x
  Vec x, lambda;                    ///< solution and constraint multipliers
};

const char* nlp_status_name(NlpResult::Status s);

/// Solves the problem with Ipopt (MUMPS); never aborts: every Ipopt status is a result.
NlpResult solve_nlp(const SparseNlp& nlp, const NlpOptions& options);

}  // namespace flexinv
