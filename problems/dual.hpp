// Forward-mode automatic differentiation with one direction per pass.
//
// Dual<T> = a + b ε with ε² = 0 carries the value a and the directional derivative b. Nesting
// (Dual<Dual<double>>) gives second directional derivatives: evaluating f(q + s v) with
// s = Dual<Dual>{0, 1} yields f, f'[v] and f''[v, v] — the J̇v terms of multibody kinematics.
// Model terms are written once as templates over the scalar type and instantiated for double and
// for the duals below; Jacobians are assembled column by column (one pass per seeded direction).
#pragma once

#include <cmath>
#include <type_traits>

#include "problems/trig.hpp"

// Forced inlining: these operators are a few flops each, but inside the large model functions
// (the serial arm's sweep) GCC's inliner budget runs out and would leave them as calls.
#ifndef FLEXINV_AD_INLINE
#define FLEXINV_AD_INLINE inline __attribute__((always_inline))
#endif

namespace flexinv {

template <class T>
struct Dual {
  T v{};  ///< value
  T d{};  ///< derivative along the seeded direction
  Dual() = default;
  Dual(double x) : v(x), d(0.0) {}  // NOLINT: implicit from constants is the point
  Dual(const T& x, const T& dx) : v(x), d(dx) {}
  template <class U = T, class = std::enable_if_t<!std::is_same_v<U, double>>>
  Dual(const U& x) : v(x), d(0.0) {}  // NOLINT

  FLEXINV_AD_INLINE Dual& operator+=(const Dual& o) {
    v += o.v;
    d += o.d;
    return *this;
  }
  FLEXINV_AD_INLINE Dual& operator-=(const Dual& o) {
    v -= o.v;
    d -= o.d;
    return *this;
  }
  FLEXINV_AD_INLINE Dual& operator*=(const Dual& o) {
    d = d * o.v + v * o.d;
    v *= o.v;
    return *this;
  }
  FLEXINV_AD_INLINE Dual& operator/=(const Dual& o) {
    T inv = T(1.0) / o.v;
    v *= inv;
    d = (d - v * o.d) * inv;
    return *this;
  }
};

template <class T>
FLEXINV_AD_INLINE Dual<T> operator+(Dual<T> a, const Dual<T>& b) {
  return a += b;
}
template <class T>
FLEXINV_AD_INLINE Dual<T> operator-(Dual<T> a, const Dual<T>& b) {
  return a -= b;
}
template <class T>
FLEXINV_AD_INLINE Dual<T> operator*(Dual<T> a, const Dual<T>& b) {
  return a *= b;
}
template <class T>
FLEXINV_AD_INLINE Dual<T> operator/(Dual<T> a, const Dual<T>& b) {
  return a /= b;
}
template <class T>
FLEXINV_AD_INLINE Dual<T> operator-(const Dual<T>& a) {
  return Dual<T>(-a.v, -a.d);
}
template <class T>
FLEXINV_AD_INLINE Dual<T> operator+(const Dual<T>& a) {
  return a;
}

template <class T>
FLEXINV_AD_INLINE Dual<T> operator+(Dual<T> a, double b) {
  a.v += b;
  return a;
}
template <class T>
FLEXINV_AD_INLINE Dual<T> operator+(double b, Dual<T> a) {
  a.v += b;
  return a;
}
template <class T>
FLEXINV_AD_INLINE Dual<T> operator-(Dual<T> a, double b) {
  a.v -= b;
  return a;
}
template <class T>
FLEXINV_AD_INLINE Dual<T> operator-(double b, const Dual<T>& a) {
  return Dual<T>(b - a.v, -a.d);
}
template <class T>
FLEXINV_AD_INLINE Dual<T> operator*(Dual<T> a, double b) {
  a.v *= b;
  a.d *= b;
  return a;
}
template <class T>
FLEXINV_AD_INLINE Dual<T> operator*(double b, Dual<T> a) {
  a.v *= b;
  a.d *= b;
  return a;
}
template <class T>
FLEXINV_AD_INLINE Dual<T> operator/(Dual<T> a, double b) {
  a.v /= b;
  a.d /= b;
  return a;
}
template <class T>
FLEXINV_AD_INLINE Dual<T> operator/(double b, const Dual<T>& a) {
  return Dual<T>(b) / a;
}

template <class T>
bool operator<(const Dual<T>& a, const Dual<T>& b) {
  return a.v < b.v;
}
template <class T>
bool operator>(const Dual<T>& a, const Dual<T>& b) {
  return a.v > b.v;
}
template <class T>
bool operator<(const Dual<T>& a, double b) {
  return a.v < b;
}
template <class T>
bool operator>(const Dual<T>& a, double b) {
  return a.v > b;
}

template <class T>
Dual<T> sin(const Dual<T>& a) {
  using std::sin, std::cos;
  return {sin(a.v), cos(a.v) * a.d};
}
template <class T>
Dual<T> cos(const Dual<T>& a) {
  using std::sin, std::cos;
  return {cos(a.v), -sin(a.v) * a.d};
}
/// sin and cos together (one evaluation of each for every level of nesting, not two; plain
/// numbers in problems/trig.hpp).
template <class T>
void sincos(const Dual<T>& a, Dual<T>& s, Dual<T>& c) {
  T sv, cv;
  sincos(a.v, sv, cv);
  s = Dual<T>(sv, cv * a.d);
  c = Dual<T>(cv, -sv * a.d);
}
template <class T>
Dual<T> exp(const Dual<T>& a) {
  using std::exp;
  T e = exp(a.v);
  return {e, e * a.d};
}
template <class T>
Dual<T> sqrt(const Dual<T>& a) {
  using std::sqrt;
  T s = sqrt(a.v);
  return {s, a.d / (2.0 * s)};
}
template <class T>
Dual<T> tanh(const Dual<T>& a) {
  using std::tanh;
  T th = tanh(a.v);
  return {th, (1.0 - th * th) * a.d};
}
template <class T>
Dual<T> atan2(const Dual<T>& y, const Dual<T>& x) {
  using std::atan2;
  T r2 = x.v * x.v + y.v * y.v;
  return {atan2(y.v, x.v), (x.v * y.d - y.v * x.d) / r2};
}

/// Value of a (possibly nested) scalar as double.
inline double value_of(double x) { return x; }
template <class T>
double value_of(const Dual<T>& x) {
  return value_of(x.v);
}

using Dual1 = Dual<double>;
using Dual2 = Dual<Dual<double>>;

}  // namespace flexinv
