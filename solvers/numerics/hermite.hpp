// Cubic Hermite interpolation on one interval [x0, x0 + h] from values and slopes at its ends:
// the C¹ spline of the collocation solution (solvers/numerics/bvp_collocation.hpp) and the
// internal-state interpolant of the servo inversions' replay (solvers/inversion/method_dae.hpp).
#pragma once

#include "solvers/numerics/types.hpp"

namespace flexinv {

/// Value y (and, if given, derivative yp) at x0 + s·h, s in [0, 1].
inline void cubic_hermite(const Vec& y0, const Vec& f0, const Vec& y1, const Vec& f1, double h,
                          double s, Vec& y, Vec* yp = nullptr) {
  const double h00 = (1 + 2 * s) * (1 - s) * (1 - s), h10 = s * (1 - s) * (1 - s);
  const double h01 = s * s * (3 - 2 * s), h11 = s * s * (s - 1);
  y = h00 * y0 + h10 * h * f0 + h01 * y1 + h11 * h * f1;
  if (!yp) return;
  const double d00 = 6 * s * s - 6 * s, d10 = 3 * s * s - 4 * s + 1, d11 = 3 * s * s - 2 * s;
  *yp = d00 * (y0 - y1) / h + d10 * f0 + d11 * f1;
}

}  // namespace flexinv
