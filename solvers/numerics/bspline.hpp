// Clamped cubic B-splines on uniform knots: s(t) = Σ_j c_j B_j(t) on [a, b] with n >= 4
// coefficients, knots a (4 times), a + i (b − a)/(n − 3) for i = 1 .. n − 4, b (4 times).
// s(a) = c_0, s(b) = c_(n−1); s is C² and lies in the convex hull of its coefficients; its
// derivative is the quadratic B-spline with coefficients 3 (c_(j+1) − c_j)/(τ_(j+4) − τ_(j+1))
// (de Boor, A Practical Guide to Splines, ch. X). Outside [a, b] s is held at its end values.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>
#include <vector>

namespace flexinv {

class CubicBSpline {
 public:
  CubicBSpline(double a, double b, int coefficients) : a_(a), b_(b), n_(coefficients) {
    if (n_ < 4 || !(b > a)) throw std::invalid_argument("CubicBSpline: needs >= 4 coefficients");
    const int spans = n_ - 3;
    knots_.resize(static_cast<size_t>(n_ + 4));
    for (int i = 0; i < n_ + 4; ++i) {
      const int k = std::clamp(i - 3, 0, spans);
      knots_[static_cast<size_t>(i)] = k == spans ? b : a + (b - a) * k / spans;
    }
  }

  int coefficients() const { return n_; }
  double start() const { return a_; }
  double end() const { return b_; }

  /// The four basis functions that may be non-zero at t (B_first .. B_first+3) and their first
  /// derivatives; outside [a, b] the end values, with zero derivatives.
  struct Local {
    int first = 0;
    std::array<double, 4> value{}, rate{};
  };
  Local at(double t) const {
    Local L;
    const bool outside = t < a_ || t > b_;
    t = std::clamp(t, a_, b_);
    const int spans = n_ - 3;
    int span = static_cast<int>(std::floor((t - a_) / (b_ - a_) * spans));
    span = std::clamp(span, 0, spans - 1);
    const int mu = span + 3;  // knot interval [τ_mu, τ_mu+1)
    L.first = mu - 3;
    // Cox–de Boor up to degree 2, then degree 3 and its derivative.
    std::array<double, 4> N{1, 0, 0, 0};
    std::array<double, 3> left{}, right{};
    std::array<double, 3> N2{};
    for (int d = 1; d <= 3; ++d) {
      left[static_cast<size_t>(d - 1)] = t - tau(mu + 1 - d);
      right[static_cast<size_t>(d - 1)] = tau(mu + d) - t;
      double saved = 0;
      for (int r = 0; r < d; ++r) {
        const double den = right[static_cast<size_t>(r)] + left[static_cast<size_t>(d - 1 - r)];
        const double tmp = den > 0 ? N[static_cast<size_t>(r)] / den : 0;
        N[static_cast<size_t>(r)] = saved + right[static_cast<size_t>(r)] * tmp;
        saved = left[static_cast<size_t>(d - 1 - r)] * tmp;
      }
      N[static_cast<size_t>(d)] = saved;
      if (d == 2) N2 = {N[0], N[1], N[2]};
    }
    L.value = N;
    if (!outside) {
      // B'_j,3 = 3 (B_j,2 /(τ_j+3 − τ_j) − B_j+1,2 /(τ_j+4 − τ_j+1)), the quadratics of this
      // interval being B_(mu−2 .. mu),2 = N2.
      for (int i = 0; i < 4; ++i) {
        const int j = L.first + i;
        double d = 0;
        if (i >= 1) {
          const double den = tau(j + 3) - tau(j);
          if (den > 0) d += N2[static_cast<size_t>(i - 1)] / den;
        }
        if (i <= 2) {
          const double den = tau(j + 4) - tau(j + 1);
          if (den > 0) d -= N2[static_cast<size_t>(i)] / den;
        }
        L.rate[static_cast<size_t>(i)] = 3 * d;
      }
    }
    return L;
  }

  /// s(t) and ṡ(t) of coefficients c (stride apart: c[j·stride]).
  double value(const double* c, double t, int stride = 1) const {
    const Local L = at(t);
    double s = 0;
    for (int i = 0; i < 4; ++i) s += L.value[static_cast<size_t>(i)] * c[(L.first + i) * stride];
    return s;
  }
  double rate(const double* c, double t, int stride = 1) const {
    const Local L = at(t);
    double s = 0;
    for (int i = 0; i < 4; ++i) s += L.rate[static_cast<size_t>(i)] * c[(L.first + i) * stride];
    return s;
  }
  /// The derivative's coefficients are d_j (c_(j+1) − c_j), j = 0 .. n − 2.
  double rate_factor(int j) const { return 3 / (tau(j + 4) - tau(j + 1)); }

 private:
  double tau(int i) const { return knots_[static_cast<size_t>(i)]; }
  double a_, b_;
  int n_;
  std::vector<double> knots_;
};

}  // namespace flexinv
