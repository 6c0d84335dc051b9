// The NLopt variant of `method: optimal` (request `optimal: {parametrisation: spline}`): the
// input as clamped cubic B-splines with a few dozen coefficients per input over the whole horizon,
// the motion simulated from rest (IDAS, solvers/simulation/simulate.hpp) with forward
// sensitivities to the coefficients, and NLopt's LD_SLSQP on the transcription's objective and
// constraints, evaluated on the request's samples:
//   * the start is rest at static equilibrium with the outputs on the path's start (the first
//     coefficient of every input is fixed to the static input, so the arm starts at rest);
//   * the servo constraint cannot hold at every sample with a few coefficients: hard (default)
//     it is the band |y_sel − y_d| <= path_tolerance on every sample of the window (or of the
//     whole horizon); soft (servo_weight > 0) the transcription's tracking term;
//   * rest at the end: v = 0 and a = 0 at the last sample (each coordinate scaled by its largest
//     value along the start's motion); hold_ends: y_sel = y_d(T) there;
//   * input_bound bounds the coefficients (a B-spline lies in the convex hull of its
//     coefficients: the input holds it everywhere, conservatively); input_rate_bound bounds the
//     derivative's coefficients (likewise); sensor bounds hold on every sample;
//   * objective: (1/T_h) Σ w_k [½ qᵀ K_e q + w_u |u|² + w_r |u̇|²] with Simpson weights (or the
//     trapezoid's on an even sample count), plus the soft servo and residual-vibration terms.
// Effects need only the simulation: every effect a model has is simulated, none is inverted.
#pragma once

#include "solvers/inversion/grid.hpp"
#include "solvers/inversion/transcription.hpp"

namespace flexinv {

struct SplineSettings {
  TranscriptionSettings base;  ///< the objective's weights, the servo and rest choices, bounds
  int coefficients = 40;       ///< per input, >= 4
  /// Hard servo: the band's half-width [output units]; 0: 1e-3 of the path's range.
  double path_tolerance = 0;
  double tol = 1e-8;          ///< NLopt: relative tolerance on the objective and the parameters
  int max_evaluations = 500;  ///< NLopt: evaluations of the objective
  /// A linear model with linear sensors: the motion from one simulation with sensitivities
  /// (affine in the coefficients), simulated again at the optimum (false: simulated at every
  /// evaluation, as for the other models).
  bool affine = true;
};

/// Solves the request with the input as splines and fills the grid (finish, or fail with the
/// termination); InfeasibleError if the static input at the start breaks the input bound.
InversionResult solve_spline(const Request& req, const SplineSettings& s, GridDriver& grid,
                             const SolveControl& control);

}  // namespace flexinv
