// Servo-constraint inversion (`method: dae`) for minimum-phase outputs: the index-1 system of
// solvers/inversion/servo_inverse.hpp with its internal dynamics integrated forward by IDAS (none
// for a flat output: the algebraic equations are solved at every sample). Non-minimum phase is
// detected before integrating — an eigenvalue with positive real part of the zero dynamics
// linearised at the start — and refused with the eigenvalues and the advice to use `bvp`.
//
// Options (request block `dae:`): rtol, atol (IDAS tolerances on the internal dynamics),
// max_steps (IDAS step budget per output interval).
#pragma once

#include "solvers/inversion/method.hpp"

namespace flexinv {

class DaeMethod final : public Method {
 public:
  std::string name() const override { return "dae"; }
  std::string description() const override {
    return "servo-constraint DAE, internal dynamics integrated forward (minimum-phase outputs)";
  }
  std::vector<MethodLimit> limits() const override;
  std::vector<MethodOption> options() const override;
  InversionResult solve(const Request& req, const MethodOptions& options,
                        const SolveControl& control) const override;
};

}  // namespace flexinv
