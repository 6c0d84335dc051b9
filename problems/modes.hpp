// Natural frequencies and mode shapes of any model, linearised at a configuration:
//   K = ∂r/∂q, D = ∂r/∂v, M = ∂r/∂a at (q, v = 0, a = 0, u = 0),
// undamped modes from K φ = ω² M φ (φ M-orthonormal); damping ratio ζ = −Re λ / |λ| of the damped
// system's eigenvalue pair nearest the mode's frequency (a mode without one within a factor 2 is
// overdamped, reported with ζ = 1). Rigid-body modes (|ω²| below 1e-12 of the highest) are reported
// as 0 Hz; negative ω² (a pose that gravity destabilises) as unstable with the growth rate √(−ω²).
#pragma once

#include <vector>

#include "problems/model.hpp"

namespace flexinv {

struct ModeInfo {
  double freq_hz = 0;
  double damping_ratio = 0;
  bool rigid = false;       ///< free rigid-body mode (zero stiffness)
  bool unstable = false;    ///< statically unstable direction (negative stiffness, e.g. gravity)
  bool overdamped = false;  ///< no oscillating eigenvalue pair near its frequency (ζ shown as 1)
  double growth_rate = 0;   ///< for unstable directions: √(−λ) [1/s]
  Vec shape;                ///< φ (nq), M-orthonormal, largest component positive
  Vec sensor_values;        ///< ∂y/∂q φ for position-level sensors, NaN for the others
};

/// `held`: coordinates (indices) held at q — removed from the linearisation (e.g. the drives of a
/// parallel robot under position control); their shape entries are zero.
std::vector<ModeInfo> modal_analysis(const Model& model, const Vec& q,
                                     const std::vector<int>& held = {});

}  // namespace flexinv
