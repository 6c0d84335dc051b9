// Inversion by optimisation (`method: optimal`): the input and the motion that make the selected
// sensors follow the path on the path window [0, T] with the least elastic energy over the whole
// horizon [−pre_actuation, T + post_actuation], from rest to rest (seed 002; Bastos, Seifried and
// Brüls' optimal-control inverse dynamics). Before and after the window the output is free, which
// is what lets a non-minimum-phase output (a flexible link's tip) be inverted without pre-set
// boundary conditions on the internal dynamics; with the servo constraint over the whole horizon
// and rest only at the start, a minimum-phase inverse is unique and equals `dae`'s.
//
// Direct transcription by Hermite–Simpson collocation on the request's grid
// (transcription.hpp), solved by Ipopt (MUMPS) from the rigid inverse; or (parametrisation:
// spline) the input as cubic B-splines, the motion simulated with sensitivities, NLopt's SLSQP
// (optimal_spline.hpp). A model's actuator saturation is a bound on its input.
//
// Options (request block `optimal:`): options() below, documented in docs/requests.md.
#pragma once

#include "solvers/inversion/method.hpp"

namespace flexinv {

class OptimalMethod final : public Method {
 public:
  std::string name() const override { return "optimal"; }
  std::string description() const override {
    return "least elastic energy subject to the dynamics and the path (direct transcription with "
           "Ipopt, or B-spline inputs with NLopt)";
  }
  std::vector<MethodLimit> limits() const override;
  std::vector<MethodOption> options() const override;
  double bytes_per_sample(const Request& req) const override;
  InversionResult solve(const Request& req, const MethodOptions& options,
                        const SolveControl& control) const override;
};

}  // namespace flexinv
