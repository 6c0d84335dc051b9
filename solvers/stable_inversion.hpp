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

#include "problems/request.hpp"
#include "solvers/control.hpp"
#include "solvers/trajectory.hpp"

namespace flexinv {

InversionResult invert_bvp(const Request& req, const SolveControl& control = {});

}  // namespace flexinv
