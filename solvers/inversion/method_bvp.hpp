// Stable inversion (`method: bvp`) for non-minimum-phase outputs.
//
// The internal dynamics of the servo-constraint problem (solvers/inversion/method_dae.hpp: the
// state components x_N left over by the partition, with x_S and u from the algebraic equations) are
// unstable for a non-minimum-phase output, so they are not integrated forward but solved as a
// two-point BVP on [−T_pre, T + T_post] (solvers/numerics/bvp_collocation.hpp):
//
//     ẋ_N = f(t, x_N),
//     W_s(t_0) (x_N(t_0) − x_N,rest(t_0)) = 0     no component along the stable eigenvectors of
//                                                the linearised zero dynamics at the start rest,
//     W_u(t_1) (x_N(t_1) − x_N,rest(t_1)) = 0     none along the unstable ones at the end rest,
//
// W_s, W_u the rows of V⁻¹ (A = V Λ V⁻¹) for the stable / unstable eigenvalues (real and
// imaginary parts of a complex pair). The solution leaves the start rest on the unstable manifold
// and reaches the end rest on the stable one: the input starts before the motion (pre-actuation)
// and rings out after it. Zero pre/post-actuation means "choose": T_pre = ln(1e8) / min Re λ_u,
// T_post = ln(1e8) / min |Re λ_s| (the slowest mode decays to 1e-8), rounded up to the grid. The
// summary reports them and the truncation error: |x_N − x_N,rest| at both ends.
//
// Linear models (the single link) have affine internal dynamics with a constant A: their BVP is
// solved exactly on the output grid by its dichotomy (solve_by_dichotomy: each mode of A in its
// own stable direction), the collocation solver only being the fallback for a nearly defective A.
// Nonlinear models (serial arms) are solved in two
// stages: the internal dynamics linearised at the start rest give a first solution; from it,
// Newton on the nonlinear problem, where every evaluation of f solves the algebraic equations
// for x_S and u and the Jacobian is the exact one of the internal dynamics
// (ServoInverse::internal_jacobian). Each Jacobian also gives the algebraic states' tangent
// ∂z/∂x_N and the inverse Jacobian of the algebraic equations: the next solve at that time (the
// next Newton iterate) starts along that tangent with that matrix — three evaluations of the
// servo constraints where a start from the first solution took seven —, and the Jacobian is kept
// while the state stays within 3e-3 of where it was taken. If Newton fails from the linear
// solution, continuation in the size of the motion: the path shrunk towards its start by s, s
// growing to 1, each solve started from the last. (Blending f_lin and f does not help: the
// nonlinear f has poles along the linear solution of a large motion.)
#pragma once

#include <map>
#include <memory>
#include <unordered_map>

#include "problems/request.hpp"
#include "solvers/inversion/method.hpp"
#include "solvers/inversion/result.hpp"
#include "solvers/inversion/servo_inverse.hpp"
#include "solvers/numerics/bvp_collocation.hpp"
#include "solvers/simulation/control.hpp"

namespace flexinv {

/// The boundary value problem of a request's stable inversion (what invert_bvp solves; the
/// benchmark hands the same problem to scipy).
struct StableInversionBvp {
  Request req;                        ///< with the pre/post-actuation actually used
  std::unique_ptr<ServoInverse> inv;  ///< servo constraints, partition, zero dynamics at the start
  int d = 0;                          ///< internal states (0: flat output, nothing to solve)
  Mat A;                              ///< zero-dynamics matrix: ẋ_N = A (x_N − x_r0) + g(t)
  Mat Ws, Wu;                         ///< boundary rows at the start (stable) and end (unstable)
  Vec xr0, xr1;                       ///< internal rest states at the start and the end
  double t0 = 0, t1 = 0;              ///< interval
  double slow_unstable = 0, slow_stable = 0;  ///< slowest rates [1/s]
  int unstable = 0;                           ///< unstable zero-dynamics eigenvalues
  bool auto_pre = false, auto_post = false;
  Vec mesh;   ///< initial mesh (100 Hz)
  Mat guess;  ///< initial guess on it
  BvpOptions options{1e-6, 0, 500000, 30, {}};
  /// g(t) = ẋ_N at the rest values (x_S, u from the algebraic equations) = g0 + E vec(Yd(t)).
  Vec forcing(double t) const;
  BvpProblem problem();  ///< refers to this object (linear or linearised)
  bool linear = true;    ///< the model's equations of motion are linear
  /// The nonlinear problem (nonlinear models; call prepare_warm_starts first).
  BvpProblem nonlinear_problem();
  /// Algebraic states along a first solution, the Newton starts of every later evaluation.
  void prepare_warm_starts(const BvpSolution& guess);
  /// Linear models: the BVP solved exactly on the uniform grid t0 + k h, k = 0..N−1 (h = 1 /
  /// the output rate), by its dichotomy. With A = V Λ V⁻¹ the modal coordinates w = V⁻¹ (x_N −
  /// x_r0) obey decoupled scalar equations ẇ_i = λ_i w_i + γ_i(t), γ = V⁻¹ g; the boundary rows
  /// fix the stable ones at the start (w_i = 0) and the unstable ones at the end, so each is
  /// integrated in its own stable direction — stable modes forward, unstable ones backward —
  /// exactly for the forcing's cubic Hermite interpolant between grid points (values and time
  /// derivatives of g from the path's derivatives one order higher): w_{k±1} = e^{±λh} w_k +
  /// Σ_j c_j h^{j+1} ψ_j(z), ψ_j(z) = ∫₀¹ e^{zτ} τ^j dτ with Re z < 0. O(N d) work and no mesh;
  /// the result is a BvpSolution on the grid (status converged, no Newton iterations). Returns
  /// false (and leaves `out` alone) — the collocation solver is used then — when A's
  /// eigenvectors are too ill-conditioned for the split (cond(V) > 1e8: a nearly defective A),
  /// when the cubic interpolant misses g at an interval's midpoint by more than the BVP
  /// tolerance (relative to max |g|: an output grid too coarse for the path), for relative
  /// degree 8 (ġ would need the path's 9th derivative) and for fewer than 2 samples.
  bool solve_by_dichotomy(BvpSolution& out) const;
  /// Moves the algebraic part of a start (x, u) at t along the tangent ∂z/∂x_N of the
  /// collocation's Jacobian nearest in time, for a change dxN of the internal states: the
  /// output grid's samples extrapolate (x, u) from the samples before, and the internal states
  /// the BVP solution gives differ from their extrapolation by the kinks of its piecewise cubic
  /// (no-op for a linear model: no Jacobians kept).
  void follow_tangent(double t, const Vec& dxN, Vec& x, Vec& u,
                      ServoInverse::Work* w = nullptr) const;

 private:
  friend std::unique_ptr<StableInversionBvp> stable_inversion_bvp(const Request&);
  Vec forcing_for(const Mat& Yd);  ///< one algebraic solve for path derivatives Yd
  void add_forcing(double t, double* out, bool overwrite) const;
  /// ẋ_N of the nonlinear internal dynamics at (t, x_N = y), and optionally its Jacobian.
  /// `estimate`: for the mesh selection's residual estimate only: the algebraic equations
  /// solved to 1e-4 of the collocation tolerance, and not kept.
  void internal_rhs(double t, const double* y, double* out, Mat* J, bool estimate = false);
  /// The accelerations at a point the algebraic equations were just solved at (into at_).
  Vec solved_accelerations(double t, const Vec& x, const Vec& u) const;
  /// (x, u) += the x and u rows of dz · dxN (dz: a tangent ∂z/∂x_N, z = [x; a; u]).
  static void move_along(const Mat& dz, const Vec& dxN, Vec& x, Vec& u);
  Vec g0_;
  Mat E_;
  Mat Yd0_;  ///< path derivatives the forcing is linearised about
  ServoInverse::Work work_;
  ServoConstraints::Instant at_;  // accelerations of the last algebraic solve
  // Algebraic states along the first solution, by time (prepare_warm_starts).
  struct Warm {
    double t;
    Vec y, x, u;
  };
  std::vector<Warm> warm_;
  // The last algebraic solve at each time, by t: the collocation evaluates the Jacobian at the
  // points (nodes, midpoints) and states where it has just evaluated the right-hand side.
  struct Solved {
    Vec y, x, u, a;
  };
  std::unordered_map<double, Solved> solved_;
  // The last Jacobian at each time, with the point it was taken at and ∂z/∂x_N there.
  struct Tangent {
    Vec y, z;
    Mat J, dz, H;
  };
  std::map<double, Tangent> tangents_;
  static constexpr double kJacobianReuse = 3e-3;
};

/// Sets up the stable inversion of a request (InfeasibleError for what it cannot invert).
std::unique_ptr<StableInversionBvp> stable_inversion_bvp(const Request& req);

/// `method: bvp`. Options (request block `bvp:`): tol, max_nodes of the collocation solver.
class BvpMethod final : public Method {
 public:
  std::string name() const override { return "bvp"; }
  std::string description() const override {
    return "stable inversion as a two-point BVP: starts on the unstable, ends on the stable "
           "manifold of the internal dynamics (non-minimum-phase outputs)";
  }
  std::vector<MethodLimit> limits() const override;
  std::vector<MethodOption> options() const override;
  InversionResult solve(const Request& req, const MethodOptions& options,
                        const SolveControl& control) const override;
};

}  // namespace flexinv
