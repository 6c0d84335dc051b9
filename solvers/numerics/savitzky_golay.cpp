#include "solvers/numerics/savitzky_golay.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>

namespace flexinv {

namespace {

/// The Savitzky–Golay window for n samples (odd, at least 5), or 0 if n is too short.
int sg_window(int window, int n) {
  int w = std::max(5, window | 1);
  if (w > n) w = (n - 1) | 1;
  return w < 5 ? 0 : w;
}

/// Savitzky–Golay coefficients (order 4) on w points: row p evaluates derivative `deriv` at point
/// p of the window (p = w/2: the centre).
struct SgKernels {
  SgKernels(int w, int deriv, double dt)
      : w(w), m(w / 2), order(std::min(4, w - 1)), deriv(deriv), dt(dt) {
    // Least-squares polynomial on w points; row p of E·pinv(V) evaluates the derivative at p.
    Mat V(w, order + 1);
    for (int i = 0; i < w; ++i)
      for (int k = 0; k <= order; ++k) V(i, k) = std::pow(static_cast<double>(i - m), k);
    P = (V.transpose() * V).ldlt().solve(V.transpose());  // (order+1) × w
  }
  Eigen::RowVectorXd at(int p) const {
    Eigen::RowVectorXd row = Eigen::RowVectorXd::Zero(w);
    const double s = static_cast<double>(p - m);
    for (int k = deriv; k <= order; ++k) {
      double c = 1;
      for (int j = 0; j < deriv; ++j) c *= static_cast<double>(k - j);
      row += c * std::pow(s, k - deriv) * P.row(k);
    }
    return row / std::pow(dt, deriv);
  }
  int w, m, order, deriv;
  double dt;
  Mat P;
};

}  // namespace

Vec savitzky_golay(const Vec& x, double dt, int window, int deriv) {
  const int n = static_cast<int>(x.size());
  const int w = sg_window(window, n);
  if (w == 0) return x;
  const SgKernels K(w, deriv, dt);
  const int m = K.m;
  const Eigen::RowVectorXd centre = K.at(m);
  Vec y(n);
  for (int i = 0; i < n; ++i) {
    if (i < m)
      y(i) = K.at(i).dot(x.segment(0, w));
    else if (i >= n - m)
      y(i) = K.at(w - (n - i)).dot(x.segment(n - w, w));
    else
      y(i) = centre.dot(x.segment(i - m, w));
  }
  return y;
}

Vec acceleration_filter(const Vec& g, int window) {
  // The centre Savitzky–Golay second-derivative kernel c (dt = 1) kills constants and lines, so
  // c = Δ²κ with κ its double cumulative sum; SG2(x) = κ * Δ²x, and Δ²x ≈ dt² ẍ: K = κ.
  const int n = static_cast<int>(g.size());
  const int w = sg_window(window, n);
  if (w == 0) return g;
  const Eigen::RowVectorXd c = SgKernels(w, 2, 1.0).at(w / 2);
  Vec kappa(w - 2);
  double s1 = 0, s2 = 0;
  for (int i = 0; i < w - 2; ++i) {
    s1 += c(i);
    s2 += s1;
    kappa(i) = s2;
  }
  const int m = w / 2;
  Vec y(n);
  for (int i = 0; i < n; ++i) {
    double s = 0;
    for (int l = 0; l < w - 2; ++l) s += kappa(l) * g(std::clamp(i - m + l + 1, 0, n - 1));
    y(i) = s;
  }
  return y;
}

}  // namespace flexinv
