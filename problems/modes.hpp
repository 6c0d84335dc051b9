// Natural frequencies and mode shapes of any model, linearised at a configuration:
//   K = ∂r/∂q, D = ∂r/∂v, M = ∂r/∂a at (q, v = 0, a = 0, u = 0),
// undamped modes from K φ = ω² M φ (φ M-orthonormal), damping ratio ζ = φᵀDφ / (2ω) (exact for
// modally damped models). Rigid-body modes (ω below 1e-6 of the highest) are reported as 0 Hz.
#pragma once

#include <vector>

#include "problems/model.hpp"

namespace flexinv {

struct ModeInfo {
  double freq_hz = 0;
  double damping_ratio = 0;
  bool rigid = false;
  Vec shape;          ///< φ (nq), M-orthonormal, largest component positive
  Vec sensor_values;  ///< ∂y/∂q φ for position-level sensors, NaN for the others
};

std::vector<ModeInfo> modal_analysis(const Model& model, const Vec& q);

}  // namespace flexinv
