// Stable inversion (`method: bvp`) for non-minimum-phase outputs.
//
// The internal dynamics of the servo-constraint problem (solvers/dae.hpp: the state components
// x_N left over by the partition, with x_S and u from the algebraic equations) are unstable for a
// non-minimum-phase output, so they are not integrated forward but solved as a two-point BVP on
// [−T_pre, T + T_post] (solvers/bvp.hpp):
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
// Linear models (the single link) have affine internal dynamics: the Jacobian is computed once
// and f needs one algebraic solve per time; nonlinear models get the exact Jacobian at every point
// and Newton with the BVP solver's damping.
#pragma once

#include <memory>

#include "problems/request.hpp"
#include "solvers/bvp.hpp"
#include "solvers/control.hpp"
#include "solvers/dae.hpp"
#include "solvers/trajectory.hpp"

namespace flexinv {

/// The boundary value problem of a request's stable inversion (what invert_bvp solves; the
/// benchmark hands the same problem to scipy).
struct StableInversionBvp {
  Request req;                       ///< with the pre/post-actuation actually used
  std::unique_ptr<DaeInverse> inv;   ///< servo constraints, partition, zero dynamics at the start
  int d = 0;                         ///< internal states (0: flat output, nothing to solve)
  Mat A;                             ///< zero-dynamics matrix: ẋ_N = A (x_N − x_r0) + g(t)
  Mat Ws, Wu;                        ///< boundary rows at the start (stable) and end (unstable)
  Vec xr0, xr1;                      ///< internal rest states at the start and the end
  double t0 = 0, t1 = 0;             ///< interval
  double slow_unstable = 0, slow_stable = 0;  ///< slowest rates [1/s]
  int unstable = 0;                  ///< unstable zero-dynamics eigenvalues
  bool auto_pre = false, auto_post = false;
  Vec mesh;                          ///< initial mesh (100 Hz)
  Mat guess;                         ///< initial guess on it
  BvpOptions options{1e-6, 0, 500000, 30, {}};
  /// g(t) = ẋ_N at the rest values (x_S, u from the algebraic equations) = g0 + E vec(Yd(t)).
  Vec forcing(double t) const;
  BvpProblem problem();              ///< refers to this object

 private:
  friend std::unique_ptr<StableInversionBvp> stable_inversion_bvp(const Request&);
  Vec forcing_for(const Mat& Yd);    ///< one algebraic solve for path derivatives Yd
  void add_forcing(double t, double* out, bool overwrite) const;
  Vec g0_;
  Mat E_;
  DaeInverse::Work work_;
};

/// Sets up the stable inversion of a request (linear models; InfeasibleError otherwise).
std::unique_ptr<StableInversionBvp> stable_inversion_bvp(const Request& req);

InversionResult invert_bvp(const Request& req, const SolveControl& control = {});

}  // namespace flexinv
