// Savitzky–Golay smoothing and differentiation of uniformly sampled signals (least-squares
// polynomials of order 4 on a sliding window; the first and last half-windows use the window at
// the record's end, evaluated off-centre).
#pragma once

#include "solvers/numerics/types.hpp"

namespace flexinv {

/// Savitzky–Golay smoothing (order 4) of uniformly sampled x: derivative `deriv` (0, 1, 2).
Vec savitzky_golay(const Vec& x, double dt, int window, int deriv);
/// The filter K that the Savitzky–Golay second derivative applies to the accelerations:
/// savitzky_golay(x, dt, window, 2) ≈ acceleration_filter(ẍ, window) away from the ends.
Vec acceleration_filter(const Vec& g, int window);

}  // namespace flexinv
