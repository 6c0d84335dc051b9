// Truncated Taylor arithmetic ("jets") in one variable.
//
// A Jet<N> holds the Taylor coefficients c[k] = f^(k)(t0)/k!, k = 0..N, of a function f of one
// variable t about a point t0. Arithmetic on jets is arithmetic on power series truncated after
// (t - t0)^N, which is exact for the coefficients that are kept:
//   product     (ab)_k = Σ_{j=0..k} a_j b_{k-j}                        (Cauchy product)
//   quotient    q = a/b   from q·b = a:  q_k = (a_k - Σ_{j=1..k} b_j q_{k-j}) / b_0
//   square root r = √a    from r·r = a:  r_k = (a_k - Σ_{j=1..k-1} r_j r_{k-j}) / (2 r_0)
//   exp, sin, cos from the ODEs e' = a'e, s' = a'c, c' = -a's, which give for k >= 1
//     k e_k = Σ_{j=1..k} j a_j e_{k-j},  k s_k = Σ j a_j c_{k-j},  k c_k = -Σ j a_j s_{k-j}.
// Every operation costs O(N²). Seeding the independent variable as t0 + 1·(t - t0) (variable())
// and composing, e.g. a geometric curve g(s) with a time profile s(t), yields the exact time
// derivatives f^(k)(t0) = k!·c[k] (up to rounding) with neither symbolic differentiation nor
// finite differences. Functions of a jet whose value is at a singularity (√0, x/0) return
// non-finite coefficients, as the derivatives there are unbounded.
#pragma once

#include <array>
#include <cmath>
#include <stdexcept>

#include "problems/trig.hpp"

#ifndef FLEXINV_AD_INLINE  // as in dual.hpp: the few-flop operators stay inline in big model code
#define FLEXINV_AD_INLINE inline __attribute__((always_inline))
#endif

namespace flexinv {

template <int N>
struct Jet {
  static_assert(N >= 0, "a Jet needs at least the value coefficient");
  std::array<double, N + 1> c{};  ///< c[k] = f^(k)(t0) / k!

  constexpr Jet() = default;
  /// A constant: all derivatives zero. Implicit so that doubles mix freely with jets.
  constexpr Jet(double value) { c[0] = value; }  // NOLINT

  /// The independent variable at t0: value t0, first derivative 1.
  static constexpr Jet variable(double t0) { return affine(t0, 1.0); }
  /// value + slope·(t - t0); e.g. slope -1 seeds a reversed time T - t.
  static constexpr Jet affine(double value, double slope) {
    Jet j(value);
    if constexpr (N >= 1) j.c[1] = slope;
    return j;
  }

  constexpr double value() const { return c[0]; }
  /// k-th derivative f^(k)(t0) = k!·c[k], k = 0..N.
  constexpr double derivative(int k) const {
    if (k < 0 || k > N) throw std::out_of_range("Jet::derivative: order outside 0..N");
    double factorial = 1.0;
    for (int i = 2; i <= k; ++i) factorial *= i;
    return c[k] * factorial;
  }

  FLEXINV_AD_INLINE constexpr Jet operator-() const {
    Jet r;
    for (int k = 0; k <= N; ++k) r.c[k] = -c[k];
    return r;
  }
  FLEXINV_AD_INLINE constexpr Jet& operator+=(const Jet& o) {
    for (int k = 0; k <= N; ++k) c[k] += o.c[k];
    return *this;
  }
  FLEXINV_AD_INLINE constexpr Jet& operator-=(const Jet& o) {
    for (int k = 0; k <= N; ++k) c[k] -= o.c[k];
    return *this;
  }
  FLEXINV_AD_INLINE constexpr Jet& operator*=(const Jet& o) { return *this = *this * o; }
  FLEXINV_AD_INLINE constexpr Jet& operator/=(const Jet& o) { return *this = *this / o; }
  // Scalars only touch the coefficients they affect (no O(N²) product with a constant jet).
  FLEXINV_AD_INLINE constexpr Jet& operator+=(double x) {
    c[0] += x;
    return *this;
  }
  FLEXINV_AD_INLINE constexpr Jet& operator-=(double x) {
    c[0] -= x;
    return *this;
  }
  FLEXINV_AD_INLINE constexpr Jet& operator*=(double x) {
    for (int k = 0; k <= N; ++k) c[k] *= x;
    return *this;
  }
  FLEXINV_AD_INLINE constexpr Jet& operator/=(double x) {
    for (int k = 0; k <= N; ++k) c[k] /= x;
    return *this;
  }

  // Hidden friends: found by argument-dependent lookup, and not templates, so the implicit
  // conversion from double applies where no scalar overload matches.
  friend FLEXINV_AD_INLINE constexpr Jet operator+(Jet a, const Jet& b) { return a += b; }
  friend FLEXINV_AD_INLINE constexpr Jet operator-(Jet a, const Jet& b) { return a -= b; }
  friend FLEXINV_AD_INLINE constexpr Jet operator+(Jet a, double x) { return a += x; }
  friend FLEXINV_AD_INLINE constexpr Jet operator+(double x, Jet a) { return a += x; }
  friend FLEXINV_AD_INLINE constexpr Jet operator-(Jet a, double x) { return a -= x; }
  friend FLEXINV_AD_INLINE constexpr Jet operator-(double x, const Jet& a) { return (-a) += x; }
  friend FLEXINV_AD_INLINE constexpr Jet operator*(Jet a, double x) { return a *= x; }
  friend FLEXINV_AD_INLINE constexpr Jet operator*(double x, Jet a) { return a *= x; }
  friend FLEXINV_AD_INLINE constexpr Jet operator/(Jet a, double x) { return a /= x; }

  friend FLEXINV_AD_INLINE constexpr Jet operator*(const Jet& a, const Jet& b) {
    Jet r;
    for (int k = 0; k <= N; ++k) {
      double s = 0.0;
      for (int j = 0; j <= k; ++j) s += a.c[j] * b.c[k - j];
      r.c[k] = s;
    }
    return r;
  }
  friend FLEXINV_AD_INLINE constexpr Jet operator/(const Jet& a, const Jet& b) {
    Jet q;
    for (int k = 0; k <= N; ++k) {
      double s = a.c[k];
      for (int j = 1; j <= k; ++j) s -= b.c[j] * q.c[k - j];
      q.c[k] = s / b.c[0];
    }
    return q;
  }
  friend FLEXINV_AD_INLINE constexpr Jet operator/(double x, const Jet& b) { return Jet(x) / b; }
};

/// The value coefficient (found by argument-dependent lookup next to dual.hpp's value_of).
template <int N>
constexpr double value_of(const Jet<N>& a) {
  return a.value();
}

template <int N>
Jet<N> sqrt(const Jet<N>& a) {
  Jet<N> r;
  r.c[0] = std::sqrt(a.c[0]);
  for (int k = 1; k <= N; ++k) {
    double s = a.c[k];
    for (int j = 1; j < k; ++j) s -= r.c[j] * r.c[k - j];
    r.c[k] = s / (2.0 * r.c[0]);
  }
  return r;
}

template <int N>
Jet<N> exp(const Jet<N>& a) {
  Jet<N> e;
  e.c[0] = std::exp(a.c[0]);
  for (int k = 1; k <= N; ++k) {
    double s = 0.0;
    for (int j = 1; j <= k; ++j) s += j * a.c[j] * e.c[k - j];
    e.c[k] = s / k;
  }
  return e;
}

/// sin and cos together: each recurrence needs the other's coefficients.
template <int N>
void sincos(const Jet<N>& a, Jet<N>& s, Jet<N>& c) {
  sincos(a.c[0], s.c[0], c.c[0]);
  for (int k = 1; k <= N; ++k) {
    double ss = 0.0;
    double cc = 0.0;
    for (int j = 1; j <= k; ++j) {
      ss += j * a.c[j] * c.c[k - j];
      cc -= j * a.c[j] * s.c[k - j];
    }
    s.c[k] = ss / k;
    c.c[k] = cc / k;
  }
}

template <int N>
Jet<N> sin(const Jet<N>& a) {
  Jet<N> s, c;
  sincos(a, s, c);
  return s;
}

template <int N>
Jet<N> cos(const Jet<N>& a) {
  Jet<N> s, c;
  sincos(a, s, c);
  return c;
}

}  // namespace flexinv
