// SparseNlp (nlp.hpp) through Ipopt's TNLP. The only file that includes Ipopt.
#include <IpIpoptApplication.hpp>
#include <IpJournalist.hpp>
#include <IpSolveStatistics.hpp>
#include <IpTNLP.hpp>
#include <algorithm>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <exception>

#include "problems/text.hpp"
#include "solvers/inversion/nlp.hpp"

namespace flexinv {

namespace {

using Ipopt::Index;
using Ipopt::Number;

class Adapter : public Ipopt::TNLP {
 public:
  Adapter(const SparseNlp& nlp, const NlpOptions& opt, NlpResult& out)
      : nlp_(nlp), opt_(opt), out_(out), x_(nlp.variables()) {
    nlp_.jacobian_structure(jr_, jc_);
    if (nlp_.has_hessian()) nlp_.hessian_structure(hr_, hc_);
  }
  std::exception_ptr error;

  bool get_nlp_info(Index& n, Index& m, Index& nnz_jac, Index& nnz_h,
                    IndexStyleEnum& style) override {
    n = nlp_.variables();
    m = nlp_.constraints();
    nnz_jac = static_cast<Index>(jr_.size());
    nnz_h = static_cast<Index>(hr_.size());
    style = C_STYLE;
    return true;
  }
  bool get_bounds_info(Index n, Number* x_l, Number* x_u, Index m, Number* g_l,
                       Number* g_u) override {
    Vec xl(n), xu(n), gl(m), gu(m);
    nlp_.bounds(xl, xu, gl, gu);
    auto big = [](double v) { return std::isfinite(v) ? v : std::copysign(1e20, v); };
    for (Index i = 0; i < n; ++i) x_l[i] = big(xl[i]), x_u[i] = big(xu[i]);
    for (Index i = 0; i < m; ++i) g_l[i] = big(gl[i]), g_u[i] = big(gu[i]);
    return true;
  }
  bool get_starting_point(Index n, bool init_x, Number* x, bool init_z, Number*, Number*, Index,
                          bool init_lambda, Number*) override {
    if (init_z || init_lambda) return false;
    if (init_x) {
      Vec x0(n);
      nlp_.start(x0);
      std::copy(x0.data(), x0.data() + n, x);
    }
    return true;
  }
  template <class F>
  bool guarded(F&& f) {
    try {
      return f();
    } catch (...) {
      if (!error) error = std::current_exception();
      return false;
    }
  }
  const Vec& view(Index n, const Number* x) {
    x_ = Eigen::Map<const Vec>(x, n);
    return x_;
  }
  bool eval_f(Index n, const Number* x, bool, Number& f) override {
    return guarded([&] {
      f = nlp_.objective(view(n, x));
      return std::isfinite(f);
    });
  }
  bool eval_grad_f(Index n, const Number* x, bool, Number* g) override {
    return guarded([&] {
      Vec grad(n);
      nlp_.gradient(view(n, x), grad);
      std::copy(grad.data(), grad.data() + n, g);
      return grad.allFinite();
    });
  }
  bool eval_g(Index n, const Number* x, bool, Index m, Number* g) override {
    return guarded([&] {
      Vec v(m);
      nlp_.constraint_values(view(n, x), v);
      std::copy(v.data(), v.data() + m, g);
      return v.allFinite();
    });
  }
  bool eval_jac_g(Index n, const Number* x, bool, Index, Index nele, Index* iRow, Index* jCol,
                  Number* values) override {
    return guarded([&] {
      if (!values) {
        for (Index k = 0; k < nele; ++k) iRow[k] = jr_[k], jCol[k] = jc_[k];
        return true;
      }
      nlp_.jacobian_values(view(n, x), values);
      return std::all_of(values, values + nele, [](double v) { return std::isfinite(v); });
    });
  }
  bool eval_h(Index n, const Number* x, bool, Number sigma, Index m, const Number* lambda, bool,
              Index nele, Index* iRow, Index* jCol, Number* values) override {
    return guarded([&] {
      if (!values) {
        for (Index k = 0; k < nele; ++k) iRow[k] = hr_[k], jCol[k] = hc_[k];
        return true;
      }
      const Vec lam = Eigen::Map<const Vec>(lambda, m);
      const Vec& xv = x ? view(n, x) : x_;
      nlp_.hessian_values(xv, sigma, lam, values);
      return std::all_of(values, values + nele, [](double v) { return std::isfinite(v); });
    });
  }
  bool intermediate_callback(Ipopt::AlgorithmMode, Index iter, Number obj, Number inf_pr, Number,
                             Number, Number, Number, Number, Number, Index, const Ipopt::IpoptData*,
                             Ipopt::IpoptCalculatedQuantities*) override {
    out_.iterations = iter;
    if (!opt_.iteration) return true;
    return guarded([&] { return opt_.iteration(iter, obj, inf_pr); });
  }
  void finalize_solution(Ipopt::SolverReturn, Index n, const Number* x, const Number*,
                         const Number*, Index m, const Number* g, const Number* lambda, Number obj,
                         const Ipopt::IpoptData*, Ipopt::IpoptCalculatedQuantities*) override {
    out_.x = Eigen::Map<const Vec>(x, n);
    out_.lambda = Eigen::Map<const Vec>(lambda, m);
    out_.objective = obj;
    Vec xl(n), xu(n), gl(m), gu(m);
    nlp_.bounds(xl, xu, gl, gu);
    double viol = 0;
    for (Index i = 0; i < m; ++i) viol = std::max({viol, gl[i] - g[i], g[i] - gu[i]});
    for (Index i = 0; i < n; ++i) viol = std::max({viol, xl[i] - x[i], x[i] - xu[i]});
    out_.constraint_violation = viol;
  }

 private:
  const SparseNlp& nlp_;
  const NlpOptions& opt_;
  NlpResult& out_;
  Vec x_;
  std::vector<int> jr_, jc_, hr_, hc_;
};

/// Ipopt's output, split into lines, to NlpOptions::log (never to stdout: the service's and the
/// CLI's stdout carry results).
class LineJournal : public Ipopt::Journal {
 public:
  explicit LineJournal(std::function<void(const std::string&)> sink)
      : Journal("flexinv", Ipopt::J_ITERSUMMARY), sink_(std::move(sink)) {}
  ~LineJournal() override {
    try {
      FlushBufferImpl();
    } catch (...) {  // a destructor during unwinding (a cancelled solve) must not throw
    }
  }

 protected:
  void PrintImpl(Ipopt::EJournalCategory, Ipopt::EJournalLevel, const char* str) override {
    for (; *str; ++str) {
      if (*str == '\n') {
        sink_(line_);
        line_.clear();
      } else {
        line_ += *str;
      }
    }
  }
  void PrintfImpl(Ipopt::EJournalCategory c, Ipopt::EJournalLevel l, const char* format,
                  va_list ap) override {
    char buf[4096];
    std::vsnprintf(buf, sizeof buf, format, ap);
    PrintImpl(c, l, buf);
  }
  void FlushBufferImpl() override {
    if (!line_.empty()) sink_(line_);
    line_.clear();
  }

 private:
  std::function<void(const std::string&)> sink_;
  std::string line_;
};

NlpResult::Status status_of(Ipopt::ApplicationReturnStatus s, std::string* text) {
  using A = Ipopt::ApplicationReturnStatus;
  using S = NlpResult::Status;
  switch (s) {
    case A::Solve_Succeeded:
      *text = "Ipopt: Solve_Succeeded";
      return S::converged;
    case A::Solved_To_Acceptable_Level:
      *text =
          "Ipopt: Solved_To_Acceptable_Level (within the acceptable, not the desired, tolerance)";
      return S::acceptable;
    case A::Infeasible_Problem_Detected:
      *text = "Ipopt: Infeasible_Problem_Detected (the constraints cannot all hold)";
      return S::infeasible;
    case A::Maximum_Iterations_Exceeded:
      *text = "Ipopt: Maximum_Iterations_Exceeded";
      return S::iteration_limit;
    case A::Maximum_CpuTime_Exceeded:
      *text = "Ipopt: Maximum_CpuTime_Exceeded";
      return S::iteration_limit;
    case A::Restoration_Failed:
      *text = "Ipopt: Restoration_Failed (no feasible point near the iterate)";
      return S::restoration_failed;
    case A::User_Requested_Stop:
      *text = "Ipopt: User_Requested_Stop";
      return S::stopped;
    case A::Search_Direction_Becomes_Too_Small:
      *text = "Ipopt: Search_Direction_Becomes_Too_Small";
      return S::failed;
    case A::Diverging_Iterates:
      *text = "Ipopt: Diverging_Iterates";
      return S::failed;
    case A::Not_Enough_Degrees_Of_Freedom:
      *text = "Ipopt: Not_Enough_Degrees_Of_Freedom (more equality constraints than variables)";
      return S::failed;
    case A::Invalid_Number_Detected:
      *text = "Ipopt: Invalid_Number_Detected (a non-finite function value)";
      return S::failed;
    case A::Error_In_Step_Computation:
      *text = "Ipopt: Error_In_Step_Computation";
      return S::failed;
    default:
      *text = "Ipopt: return status " + std::to_string(static_cast<int>(s));
      return S::failed;
  }
}

}  // namespace

const char* nlp_status_name(NlpResult::Status s) {
  switch (s) {
    case NlpResult::Status::converged:
      return "converged";
    case NlpResult::Status::acceptable:
      return "acceptable";
    case NlpResult::Status::infeasible:
      return "infeasible";
    case NlpResult::Status::iteration_limit:
      return "iteration_limit";
    case NlpResult::Status::restoration_failed:
      return "restoration_failed";
    case NlpResult::Status::stopped:
      return "stopped";
    case NlpResult::Status::failed:
      return "failed";
  }
  return "failed";
}

NlpResult solve_nlp(const SparseNlp& nlp, const NlpOptions& opt) {
  NlpResult out;
  Ipopt::SmartPtr<Adapter> tnlp = new Adapter(nlp, opt, out);
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app = IpoptApplicationFactory();
  Ipopt::OptionsList& o = *app->Options();
  o.SetIntegerValue("print_level", 0);  // the console journal: silent
  o.SetStringValue("sb", "yes");        // no banner
  o.SetNumericValue("tol", opt.tol);
  o.SetNumericValue("constr_viol_tol", opt.constraint_tol);
  o.SetIntegerValue("max_iter", opt.max_iterations);
  o.SetNumericValue("max_cpu_time", opt.max_cpu_time);
  o.SetStringValue("linear_solver", "mumps");
  o.SetStringValue("mu_strategy", "adaptive");
  // AMD: on the transcription's banded KKT matrices 3-5x faster than MUMPS' automatic choice.
  o.SetIntegerValue("mumps_pivot_order", 0);
  // MUMPS' workspace beyond its estimate: Ipopt's default 1000 % has it zero-fill ten times what
  // the factor needs (half the solve time on the transcription); it grows it when short.
  o.SetIntegerValue("mumps_mem_percent", 50);
  if (nlp.has_hessian() && !nlp.is_qp()) {
    // Exact Hessians of a nonlinear problem: the first step from multipliers 0 (the Hessian is
    // then the objective's) rather than their least-squares estimate, which costs a
    // factorisation and a symbolic analysis of its own (the Sawyer: 0.8 s of 4.3) and did not
    // lead anywhere better (see sawyer_optimal.yaml on where that problem is nonconvex).
    o.SetNumericValue("constr_mult_init_max", 0);
  }
  if (!nlp.has_hessian()) o.SetStringValue("hessian_approximation", "limited-memory");
  o.SetNumericValue("obj_scaling_factor", nlp.objective_scaling());
  // Inequalities (bounds on variables that do not fix them, rows with g_l < g_u).
  Vec xl, xu, gl, gu;
  nlp.bounds(xl, xu, gl, gu);
  bool bounded_rows = false, bounded_vars = false;
  for (Eigen::Index i = 0; i < gl.size(); ++i) bounded_rows |= gl[i] < gu[i];
  for (Eigen::Index i = 0; i < xl.size(); ++i)
    bounded_vars |= xl[i] < xu[i] && (std::isfinite(xl[i]) || std::isfinite(xu[i]));
  if ((bounded_rows || bounded_vars) && nlp.objective_scaling() != 1) {
    // The barrier at 1e-4 of the objective's scale (bound multipliers from it): Ipopt's
    // default 0.1 is 1e-13 of a scaled QP's objective, and the iterates then crawl along the
    // bounds (500 iterations for an input bound on the TEMSRAD tip; 14-35 with this start).
    o.SetNumericValue("mu_init", 1e-4 * nlp.objective_scaling());
    o.SetStringValue("bound_mult_init_method", "mu-based");
  }
  if (bounded_rows || nlp.is_qp()) {
    // MUMPS' threshold pivoting 100x stricter than Ipopt's 1e-6: less strict, its factors of
    // KKT matrices with slacks were inaccurate enough that Ipopt regularised every iteration
    // (TEMSRAD tip, soft servo, |eps_base| <= 3e-4: > 100 iterations; now 17, each ~1.6x), and
    // on equality-constrained QPs its inertia was off often enough that a regularised first
    // step needed 1-6 more (OSU tip: 4 iterations at 1e-6, 1 at 1e-4).
    o.SetNumericValue("mumps_pivtol", 1e-4);
  }
  if (nlp.is_qp() && !bounded_rows && !bounded_vars) {
    // An equality-constrained QP: the Newton step is the solution, up to the KKT solve's
    // accuracy; the filter line search halved it six times on the TEMSRAD tip (from the rigid
    // start, infeasible by 0.6) and took 5 iterations where one does.
    o.SetStringValue("accept_every_trial_step", "yes");
    // And from any multipliers: their least-squares estimate (one more factorisation, 0.16 s of
    // the TEMSRAD tip's 0.7 s) does not change that step.
    o.SetNumericValue("constr_mult_init_max", 0);
  }
  if (nlp.is_qp()) {
    o.SetStringValue("jac_c_constant", "yes");
    o.SetStringValue("jac_d_constant", "yes");
    o.SetStringValue("hessian_constant", "yes");
  }
  if (!opt.derivative_test.empty()) {
    o.SetStringValue("derivative_test", opt.derivative_test);
    // At the given start, not at a random point within 10 of it: forward differences of
    // residuals of size K·10 lose 1e-4 to rounding there.
    o.SetNumericValue("point_perturbation_radius", 0);
    if (!opt.derivative_test_log.empty()) {
      o.SetStringValue("output_file", opt.derivative_test_log);
      o.SetIntegerValue("file_print_level", 4);
    }
  }
  if (opt.log) {
    Ipopt::SmartPtr<Ipopt::Journal> j = new LineJournal(opt.log);
    j->SetAllPrintLevels(Ipopt::J_ITERSUMMARY);
    app->Jnlst()->AddJournal(j);
  }
  if (app->Initialize() != Ipopt::Solve_Succeeded) {
    out.message = "Ipopt: could not initialise (options)";
    return out;
  }
  const Ipopt::ApplicationReturnStatus s = app->OptimizeTNLP(Ipopt::GetRawPtr(tnlp));
  if (tnlp->error) std::rethrow_exception(tnlp->error);
  out.status = status_of(s, &out.message);
  // A restoration phase called at a point that is feasible (the constraints within their
  // tolerance) and whose overall scaled KKT error is within 10x Ipopt's acceptable level (1e-5)
  // gives up on the last digits, not on the problem: report it as acceptable, saying so (the
  // replay still judges the result).
  if (out.status == NlpResult::Status::restoration_failed && Ipopt::IsValid(app->Statistics())) {
    double dual = 0, viol = 0, compl_ = 0, kkt = 0;
    app->Statistics()->ScaledInfeasibilities(dual, viol, compl_, kkt);
    if (out.constraint_violation <= opt.constraint_tol && kkt <= 1e-5) {
      out.status = NlpResult::Status::acceptable;
      out.message = "Ipopt: Restoration_Failed at a point feasible to " +
                    num_text(out.constraint_violation) + " with a scaled KKT error of " +
                    num_text(kkt) + " (dual infeasibility " + num_text(dual) +
                    "): accepted at that level, not at tol";
    }
  }
  return out;
}

}  // namespace flexinv
