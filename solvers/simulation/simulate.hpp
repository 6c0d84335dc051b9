// Forward simulation: the model's residual r(t, q, v, v̇, u(t)) = 0 as an implicit ODE for SUNDIALS
// IDAS, unknowns y = [q; v], y' = [q̇; v̇]:
//
//   F(t, y, y') = [ q̇ − v ;  r(t, q, v, v̇, u(t)) ],
//   ∂F/∂y + c_j ∂F/∂y' = [ c_j I   −I ;  ∂r/∂q   ∂r/∂v + c_j M ],
//
// with the Jacobian from automatic differentiation of the model (never difference quotients).
// Initial accelerations are computed from the initial state, so the initial conditions are
// consistent by construction.
#pragma once

#include <functional>
#include <string>

#include "problems/model.hpp"
#include "solvers/simulation/control.hpp"

namespace flexinv {

/// u(t): writes nu values.
using InputFunction = std::function<void(double t, double* u)>;

struct SimulationOptions {
  double rtol = 1e-8;
  double atol = 1e-10;
  double max_step = 0;      ///< 0: no limit [s]
  long max_steps = 500000;  ///< per output interval
  /// Stop the integrator at every output time: needed when the input has kinks there (sampled
  /// inputs interpolated piecewise); unnecessary for smooth input functions.
  bool stop_at_outputs = false;
  /// Progress, cancellation and time limit; may be null.
  const SolveControl* control = nullptr;
  const char* stage = "simulate";  ///< stage name in progress reports
  std::string validate() const;    ///< empty if valid, else which option is out of range
};

struct SimulationResult {
  bool ok = false;
  std::string message;  ///< why it stopped, when !ok
  Vec t;                ///< output times
  Mat q, v, a, u, y;    ///< one row per output time
  long steps = 0, residual_evals = 0, jacobian_evals = 0;
  double wall_time_s = 0;
};

/// Simulates from (q0, v0) at t_out[0] and reports at every t_out (increasing).
SimulationResult simulate(const Model& model, const InputFunction& input, const Vec& q0,
                          const Vec& v0, const Vec& t_out, const SimulationOptions& opt = {});

/// An input with parameters p (np of them): u(t; p) and ∂u/∂p.
struct ParametricInput {
  int parameters = 0;
  InputFunction value;
  /// ∂u/∂p at t: writes nu × np values, column-major (column j: ∂u/∂p_j).
  std::function<void(double t, double* du_dp)> jacobian;
};

/// A simulation and its forward sensitivities s_j = ∂(q, v, a)/∂p_j at every output time.
struct SensitivityResult {
  SimulationResult sim;
  std::vector<Mat> dq, dv, da;  ///< per output time: nq × np
};

/// simulate() with forward sensitivities to the input's parameters (the initial state does not
/// depend on them). IDAS solves, besides F(t, y, y') = 0, for every parameter
///   ∂F/∂y s_j + ∂F/∂y' s'_j + ∂F/∂p_j = 0,   ∂F/∂p_j = [0; ∂r/∂u ∂u/∂p_j],
/// staggered, with the sensitivities in the error test; their initial values are s_j = 0 and
/// s'_j = [0; −M⁻¹ ∂r/∂u ∂u/∂p_j] at t_out[0], consistent like the state's.
SensitivityResult simulate_sensitivities(const Model& model, const ParametricInput& input,
                                         const Vec& q0, const Vec& v0, const Vec& t_out,
                                         const SimulationOptions& opt = {});

}  // namespace flexinv
