// The servo-constraint problem reduced to index 1: what `method: dae` integrates forward and
// `method: bvp` solves as a boundary value problem.
//
// The DAE  M(q) v̇ = f(q, v) + B u,  q̇ = v,  y_sel(q) = y_d(t)  has index r + 1 for relative degree
// r (3 for rigid arms and collocated outputs, 5 for flexible-joint arms), beyond what IDAS
// solves. Index reduction used here: the derivative array of the servo constraint up to the
// relative degree (solvers/inversion/servo_constraints.hpp) with coordinate partitioning — a
// "minimal extension" in the state x = [q; v]:
//   * the p = Σ r_i hidden constraints φ(t, x) = 0 determine p state components x_S (chosen by
//     column-pivoted QR of ∂φ/∂x at the start: the best-conditioned ones); they become algebraic;
//   * the remaining 2n − p components x_N are the internal dynamics, integrated by IDAS;
//   * ψ(t, x, u) = 0 determines u (its Jacobian in u, the decoupling matrix, is invertible).
// The reduced system, unknowns z = [x; a; u], a = v̇,
//     ẋ_N = (v or a)_N,   r(t, q, v, a, u) = 0,   φ(t, x) = 0,   ψ(t, x, u) = 0,
// has index 1 and exact Jacobians (dual numbers on the model and on the Taylor jets). If p = 2n
// the output is flat (rigid arms, flexible-joint arms, undamped spring chains): there are no
// internal dynamics and the same algebraic equations are solved by Newton at each sample.
//
// Consistent initial conditions are computed: the arm rests on the path's start (paths rest
// before t = 0), so z(t_start) is the rest state r(q, 0, 0, u) = 0, y_sel(q) = y_d (Newton), and
// ż = 0. Every returned sample is projected back onto the constraints (Newton on x_S, u with x_N
// from IDAS), so constraint residuals are at round-off.
//
// Non-minimum phase is detected before integrating: the zero dynamics (the internal dynamics with
// the output held) are linearised at the start, and an eigenvalue with positive real part stops
// the solve with the eigenvalues and the advice to use `bvp`.
#pragma once

#include <complex>
#include <memory>

#include "problems/request.hpp"
#include "solvers/inversion/grid.hpp"
#include "solvers/inversion/result.hpp"
#include "solvers/inversion/servo_constraints.hpp"
#include "solvers/simulation/control.hpp"

namespace flexinv {

class ServoInverse {
 public:
  /// Rest state at t0, relative degrees, partition, zero dynamics. Throws InputError for a path
  /// too rough for the relative degree.
  ServoInverse(std::shared_ptr<const Model> model, std::vector<int> outputs,
               std::shared_ptr<const Path> path, double t0, const std::string& origin);

  const ServoConstraints& servo() const { return *servo_; }
  const Vec& x0() const { return x0_; }
  const Vec& u0() const { return u0_; }
  /// State components of the internal dynamics (empty: flat output).
  const std::vector<int>& differential() const { return N_; }
  const std::vector<int>& algebraic() const { return S_; }
  /// Eigenvalues of the linearised zero dynamics at the start [1/s], and their matrix
  /// (ẋ_N = A (x_N − x_N,rest) to first order, the output held).
  const Eigen::VectorXcd& zero_dynamics() const { return zd_; }
  const Mat& zero_dynamics_matrix() const { return Azd_; }
  /// ∂z/∂x_N at the rest state (internal_jacobian's tangent there; empty for a flat output).
  const Mat& rest_tangent() const { return rest_dz_; }
  /// Eigenvalues with positive real part, by increasing real part.
  std::vector<std::complex<double>> unstable_zero_dynamics() const;
  /// Throws InfeasibleError (with the unstable eigenvalues and the advice to use bvp) for a
  /// non-minimum-phase output.
  void require_minimum_phase() const;

  /// Quasi-Newton workspace: the inverse Jacobian, updated by Broyden's formula.
  struct Work {
    Mat H;
    bool have = false;
    long evaluations = 0, jacobians = 0;  ///< servo-constraint evaluations / exact Jacobians
    /// A step below this (relative) ends the iteration without another evaluation. 1e-11: the
    /// samples of a trajectory; the stable inversion's collocation, whose tolerance is far
    /// coarser, asks less of the evaluations of its right-hand side.
    double step_tol = 1e-11;
    Mat Yd;                 // path derivatives
    Vec d, Hy;              // step, H · ΔF
    Eigen::RowVectorXd dH;  // dᵀ H
    Vec z, F;               // [x; u] and the residual (linear models)
    Vec Fa, Fb;             // residuals of the iteration (nonlinear models)
    /// Solve in the joint form (ServoConstraints::joint_residual, where joint_form()): the
    /// acceleration coefficients `alpha` are unknowns beside x_S and u — the guess on entry
    /// (computed from x and u if it is not of size n·depth) and the solution on return.
    bool joint = false;
    Vec alpha;
    /// The joint form's measured contraction: the size of the last step taken after an
    /// evaluation over the step before it (about the inverse Jacobian's error along that one),
    /// and the solves since.
    double contraction = 0;
    long contraction_age = 0;
  };
  /// True if the servo constraints are affine in (x, u, Yd) (a linear model with linear
  /// outputs, checked at construction): each sample is then one solve with a fixed matrix, no
  /// evaluation of the constraints on Taylor jets.
  bool linear() const { return linear_ != nullptr; }
  /// Whether the samples are solved in the joint form (Work::joint): a flat output of a
  /// nonlinear model that needs accelerations. Each evaluation is then one residual pass and one
  /// sensor pass instead of the mass matrix and a pass per order, for n·depth more unknowns in
  /// the quasi-Newton algebra.
  bool joint_form() const { return joint_; }
  /// Solves φ = 0, ψ = 0 at t for x_S and u, x_N = x[differential()] fixed; x and u hold the
  /// guess on entry. Throws InfeasibleError (out of reach, singular) with the time. If F is
  /// given it receives the residual [φ; ψ] of the last evaluation (before the last, tiny step;
  /// in the joint form followed by the motion's r_0..r_{d−1}),
  /// and `at` that evaluation's accelerations and mass matrix (in the joint form: none, `at->a`
  /// empty; the accelerations are w.alpha's first n).
  void solve_algebraic(double t, Vec& x, Vec& u, Work& w, Vec* F = nullptr,
                       ServoConstraints::Instant* at = nullptr) const;
  /// The same for given path derivatives Yd(i, k) = y_d,i^(k) (t is used in messages only).
  void solve_algebraic_for(const Mat& Yd, double t, Vec& x, Vec& u, Work& w, Vec* F = nullptr,
                           ServoConstraints::Instant* at = nullptr) const;

  // The index-1 system for IDAS, z = [x; a; u] (3n + m), rows [ẋ_N; r; φ; ψ].
  int nz() const { return 3 * model_->nq() + model_->nu(); }
  void dae_residual(double t, const Vec& z, const Vec& zp, Vec& F) const;
  /// How dae_jacobian forms the servo rows of a nonlinear model (affine constraints: always
  /// their constant matrix).
  enum class ServoRows {
    /// Exact, by dual jets.
    exact,
    /// Forward differences of the constraints: one evaluation per column, a third of a dual
    /// pass, accurate to about 1e-7 relative — what IDAS's Newton iteration needs (its solution
    /// does not depend on it), not what the zero dynamics are computed from.
    differences,
    /// Exact, and z is on the constraints' accelerations (a = α_0(x, u), as every point the
    /// algebraic equations were solved at): the rows of an output of relative degree 2 then
    /// follow from the residual's Jacobians by the chain rule (ServoConstraints), the others by
    /// dual jets.
    consistent,
  };
  /// ∂F/∂z + cj ∂F/∂ż.
  void dae_jacobian(double t, const Vec& z, double cj, Mat& J,
                    ServoRows rows = ServoRows::exact) const;
  /// ∂ẋ_N/∂x_N of the internal dynamics at (t, z), the algebraic equations eliminated; with
  /// `dz` also ∂z/∂x_N (nz × |N|: the identity in the rows of x_N, the algebraic rest's response
  /// in the others), the tangent along which an algebraic solve at a nearby x_N starts; with
  /// `H` the inverse Jacobian that solve iterates with (of [φ; ψ] in x_S and u, Work::H).
  Mat internal_jacobian(double t, const Vec& z, Mat* dz = nullptr, Mat* H = nullptr) const;
  /// Column of z holding the derivative of state component i (v_i or a_i).
  int derivative_column(int i) const;

 private:
  std::shared_ptr<const Model> model_;
  std::vector<int> out_;
  std::shared_ptr<const Path> path_;
  std::unique_ptr<ServoConstraints> servo_;
  Vec x0_, u0_;
  std::vector<int> N_, S_;
  Eigen::VectorXcd zd_;
  Mat Azd_, rest_dz_;
  // [φ; ψ](x, u; Yd) = F0 + J [x; u] + P vec(Yd) for a linear model (linear()): J and P taken
  // from the constraints themselves, H the inverse of J's columns of x_S and u.
  struct Affine {
    Vec F0;
    Mat J, P, H;
  };
  std::unique_ptr<const Affine> linear_;
  bool joint_ = false;
  /// ∂G/∂[x_S; u; α] of the joint form by forward differences (an iteration matrix: the
  /// solution does not depend on it).
  Mat joint_jacobian(const Mat& Yd, const Vec& x, const Vec& u, const Vec& alpha) const;
  void setup_linear(double t0);
  /// The servo rows of dae_jacobian by forward differences (columns of a, zero, untouched);
  /// false if an evaluation was not finite (the caller then takes the exact ones).
  bool difference_servo_rows(double t, const Vec& z, Eigen::Block<Mat> rows) const;
};

/// The samples of a servo-constraint inversion (dae, bvp) on the grid driver: each sample is
/// completed from its internal state by the algebraic equations; the summary gets the servo
/// constraints' residuals order by order, and the replay the exact input between samples.
class ServoSampler {
 public:
  ServoSampler(GridDriver& grid, const ServoInverse& inv);
  /// Completes sample k at time t: x_N = x[differential()] is kept, x_S and u are solved from
  /// the guess in x, u (both updated; in the joint form with the accelerations' coefficients
  /// extrapolated from the last samples); the equations' and servo constraints' residuals there
  /// and the path error are taken into the summary's maxima.
  void record(Eigen::Index k, double t, Vec& x, Vec& u);
  /// Summary, peaks, and the replay from the state of sample 0.
  InversionResult finish(const SolveControl& control);
  /// State x = [q; v] and input of sample k predicted from the samples before by polynomial
  /// extrapolation (quartic when 5 exist, cubic when 4, else the last): the Newton start. Not
  /// quintic: the samples' round-off (1e-13 to 1e-12 relative in a flexible-joint arm's motor
  /// angles), amplified by the extrapolation's weights (Σ|w| 31 for quartic, 63 for quintic),
  /// then decides whether the first step is below the quasi-Newton's acceptance: quartic needs
  /// 9 % fewer evaluations on the Spong arm, 2–3 % fewer in bvp, degrees 3, 5, 6, 7 and least
  /// squares fits of 4 to 9 samples more.
  void extrapolate(Eigen::Index k, Vec& x, Vec& u) const;
  /// The algebraic solves' workspace (a caller with a better inverse Jacobian may set it).
  ServoInverse::Work& work() { return work_; }
  /// State x = [q; v] of a recorded sample.
  Vec state(Eigen::Index k) const;
  Mat dXN;  ///< ẋ_N per sample (for interpolation)

 private:
  GridDriver& grid_;
  const ServoInverse& inv_;
  ServoInverse::Work work_;
  ServoConstraints::Instant at_;
  Vec F_;              // servo residual of the last sample
  Vec q_, v_, a_, r_;  // the sample's state, accelerations, equation residual
  // The joint form's acceleration coefficients of the last samples (column j: sample k − 1 − j,
  // valid ones: alpha_count_), the next sample's guess by the same extrapolation as x and u.
  Mat alpha_last_;
  int alpha_count_ = 0;
  Eigen::Index last_k_ = -1;
  std::vector<double> servo_max_;   // per derivative order
  std::vector<double> motion_max_;  // the joint form's r_k, per order k
};

}  // namespace flexinv
