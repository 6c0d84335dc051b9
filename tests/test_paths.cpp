// Tests of Taylor jets and reference paths against closed forms and finite differences.
#include <gtest/gtest.h>

#include <unistd.h>
#include "test_support.hpp"

#include <bit>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <functional>
#include <numbers>
#include <random>

#include "problems/jet.hpp"
#include "problems/path.hpp"
#include "problems/text.hpp"

namespace flexinv {
namespace {

constexpr double kPi = std::numbers::pi;

std::unique_ptr<Path> parse(const std::string& yaml, int dim,
                            const std::string& origin = "req.yaml") {
  Field f = Field::load_string(yaml, origin);
  return parse_path(f.required("path"), dim);
}

Eigen::MatrixXd at(const Path& p, double t, int order = kPathMaxOrder) {
  Eigen::MatrixXd out;
  p.eval(t, order, out);
  return out;
}

using test::error_of;
using test::expect_contains;

// Derivative k+1 returned by eval must match the central difference of derivative k, k < 5,
// relative to the size of derivative k+1 over the whole path.
void expect_fd_consistent(const Path& p, const std::vector<double>& times, double h = 1e-5) {
  constexpr int kChecked = 5;
  Eigen::VectorXd scale = Eigen::VectorXd::Zero(kChecked + 1);
  for (int i = 0; i <= 1000; ++i) {
    Eigen::MatrixXd d = at(p, p.duration() * i / 1000.0, kChecked);
    for (int k = 0; k <= kChecked; ++k)
      scale(k) = std::max(scale(k), d.col(k).cwiseAbs().maxCoeff());
  }
  for (double t : times) {
    Eigen::MatrixXd plus = at(p, t + h, kChecked), minus = at(p, t - h, kChecked),
                    mid = at(p, t, kChecked);
    for (int k = 0; k < kChecked; ++k) {
      for (int i = 0; i < p.dim(); ++i) {
        double fd = (plus(i, k) - minus(i, k)) / (2 * h);
        EXPECT_NEAR(mid(i, k + 1), fd, 1e-6 * scale(k + 1))
            << p.describe() << " t = " << t << " coordinate " << i << " derivative " << k + 1;
      }
    }
  }
}

double planar_speed(const Path& p, double t) {
  Eigen::MatrixXd d = at(p, t, 1);
  return std::hypot(d(0, 1), d(1, 1));
}

double max_speed_on_grid(const Path& p) {
  double vmax = 0;
  for (int i = 0; i <= 20000; ++i) vmax = std::max(vmax, planar_speed(p, p.duration() * i / 2e4));
  return vmax;
}

// ------------------------------------------------------------------------------------- jets

TEST(Jet, SinOfExpMatchesStirlingClosedForm) {
  // d^n/dt^n sin(e^t) = Σ_k S(n,k) e^{kt} sin(e^t + kπ/2), S = Stirling numbers of the 2nd kind
  // (Faà di Bruno with every derivative of the inner function equal to e^t).
  constexpr int N = 6;
  double S[N + 1][N + 1] = {};
  S[0][0] = 1;
  for (int n = 1; n <= N; ++n)
    for (int k = 1; k <= n; ++k) S[n][k] = k * S[n - 1][k] + S[n - 1][k - 1];
  const double t0 = 0.7;
  Jet<N> f = sin(exp(Jet<N>::variable(t0)));
  for (int n = 0; n <= N; ++n) {
    double exact = n == 0 ? std::sin(std::exp(t0)) : 0.0;
    for (int k = 1; k <= n; ++k)
      exact += S[n][k] * std::exp(k * t0) * std::sin(std::exp(t0) + k * kPi / 2);
    EXPECT_NEAR(f.derivative(n), exact, 1e-12 * std::abs(exact)) << "order " << n;
  }
}

TEST(Jet, QuotientOfSqrtAndCosMatchesLeibniz) {
  // g = u/v with u = √(1+t²), v = 2 + cos t. Closed forms: u' = t/u, u'' = 1/u³,
  // u''' = -3t/u⁵, u'''' = (12t² - 3)/u⁷; v^(k) = cos(t + kπ/2). From u = g·v (Leibniz):
  // g^(n) = (u^(n) - Σ_{k<n} C(n,k) g^(k) v^(n-k)) / v.
  const double t = 0.4;
  const double u = std::sqrt(1 + t * t);
  const double du[5] = {u, t / u, 1 / std::pow(u, 3), -3 * t / std::pow(u, 5),
                        (12 * t * t - 3) / std::pow(u, 7)};
  double dv[5];
  for (int k = 0; k < 5; ++k) dv[k] = (k == 0 ? 2.0 : 0.0) + std::cos(t + k * kPi / 2);
  const double binom[5][5] = {{1}, {1, 1}, {1, 2, 1}, {1, 3, 3, 1}, {1, 4, 6, 4, 1}};
  double g[5];
  for (int n = 0; n < 5; ++n) {
    double s = du[n];
    for (int k = 0; k < n; ++k) s -= binom[n][k] * g[k] * dv[n - k];
    g[n] = s / dv[0];
  }
  using J4 = Jet<4>;
  J4 x = J4::variable(t);
  J4 f = sqrt(1.0 + x * x) / (2.0 + cos(x));
  for (int n = 0; n < 5; ++n)
    EXPECT_NEAR(f.derivative(n), g[n], 1e-12 * std::abs(g[n])) << "order " << n;
}

TEST(Jet, ScalarMixingAndReversedSeed) {
  using J3 = Jet<3>;
  // 1/(3 - t) at t0 = 1: derivatives k!/(3 - t)^{k+1}.
  J3 f = 1.0 / (3.0 - J3::variable(1.0));
  EXPECT_NEAR(f.derivative(3), 6.0 / 16.0, 1e-15);
  // (T - t)² seeded with slope -1: d/dt = -2(T - t), d²/dt² = 2.
  J3 r = J3::affine(2.0, -1.0);
  J3 q = r * r;
  EXPECT_DOUBLE_EQ(q.derivative(1), -4.0);
  EXPECT_DOUBLE_EQ(q.derivative(2), 2.0);
  EXPECT_DOUBLE_EQ(q.derivative(3), 0.0);
}

// The remembered sin/cos of plain numbers returns libm's values bit for bit: for repeated
// arguments, after the memo has been overwritten, and for −0 (a distinct key from +0).
TEST(Sincos, RememberedValuesAreLibmsBitForBit) {
  std::mt19937 g(3);
  std::uniform_real_distribution<double> d(-10, 10);
  std::vector<double> xs;
  for (int i = 0; i < 40; ++i) xs.push_back(d(g));
  xs.push_back(0.0);
  xs.push_back(-0.0);
  for (int round = 0; round < 3; ++round)
    for (size_t i = 0; i < xs.size(); ++i) {
      const double x = xs[(i * 7 + round) % xs.size()];
      for (int repeat = 0; repeat < 2; ++repeat) {
        double s = 0, c = 0;
        sincos(x, s, c);
        EXPECT_EQ(std::bit_cast<std::uint64_t>(s), std::bit_cast<std::uint64_t>(std::sin(x))) << x;
        EXPECT_EQ(std::bit_cast<std::uint64_t>(c), std::bit_cast<std::uint64_t>(std::cos(x))) << x;
      }
    }
  double s = 0, c = 0;
  sincos(-0.0, s, c);
  EXPECT_TRUE(std::signbit(s));
  sincos(0.0, s, c);
  EXPECT_FALSE(std::signbit(s));
  sincos(NAN, s, c);
  EXPECT_TRUE(std::isnan(s) && std::isnan(c));
}

// --------------------------------------------------------------------------- rest_to_rest

TEST(RestToRest, Order9EndsMidpointAndDerivatives) {
  auto p = parse("path: {type: rest_to_rest, start: [0, 1], end: [2, -1], duration: 2}", 2);
  EXPECT_EQ(p->dim(), 2);
  EXPECT_DOUBLE_EQ(p->duration(), 2.0);
  EXPECT_EQ(p->continuity(), 4);
  const Eigen::Vector2d start(0, 1), end(2, -1), delta = end - start;
  const double T = 2;
  EXPECT_EQ(at(*p, 0).col(0), start);
  EXPECT_EQ(at(*p, T).col(0), end);
  EXPECT_EQ(at(*p, -3).col(0), start);
  EXPECT_EQ(at(*p, T + 3).col(0), end);
  // Midpoint: σ9(½) = ½, σ9'(½) = 630/256, σ9''(½) = 0, σ9'''(½) = -630/8, σ9''''(½) = 0.
  Eigen::MatrixXd mid = at(*p, T / 2);
  EXPECT_NEAR((mid.col(0) - (start + end) / 2).norm(), 0, 1e-15);
  EXPECT_NEAR((mid.col(1) - delta * (630.0 / 256) / T).norm(), 0, 1e-13);
  EXPECT_NEAR(mid.col(2).norm(), 0, 1e-12);
  EXPECT_NEAR((mid.col(3) - delta * (-630.0 / 8) / std::pow(T, 3)).norm(), 0, 1e-11);
  EXPECT_NEAR(mid.col(4).norm(), 0, 1e-10);
  // Derivatives 1..4 vanish approaching both ends (τ⁵ behaviour); derivative 5 jumps to
  // σ9^(5)(0)·Δ/T⁵ = 126·120·Δ/T⁵.
  // (At ε = 1e-12 derivative k is O(ε^{5-k}); derivative 4 is about 1e-9.)
  for (double t : {1e-12, T - 1e-12}) {
    Eigen::MatrixXd d = at(*p, t);
    for (int k = 1; k <= 4; ++k) EXPECT_LT(d.col(k).norm(), 1e-8) << "t " << t << " k " << k;
  }
  EXPECT_NEAR(at(*p, 1e-12)(0, 5), 126 * 120 * delta(0) / std::pow(T, 5), 1e-6);
  expect_fd_consistent(*p, {0.01, 0.3, 0.77, 1.0, 1.41, 1.99});
}

TEST(RestToRest, Order7IsC3AndItsFourthDerivativeJumps) {
  auto p = parse("path: {type: rest_to_rest, start: [0.5], end: [1.5], duration: 1, order: 7}", 1);
  EXPECT_EQ(p->continuity(), 3);
  EXPECT_EQ(at(*p, -1e-12)(0, 4), 0.0);
  EXPECT_NEAR(at(*p, 1e-12)(0, 4), 840.0, 1e-6);  // σ7 = 35τ⁴ + ...: 4th derivative 35·4!
  for (int k = 1; k <= 3; ++k) EXPECT_LT(std::abs(at(*p, 1e-12)(0, k)), 1e-8);
  expect_fd_consistent(*p, {0.1, 0.5, 0.9});

  std::string msg = error_of([&] { require_continuity(*p, 4, "req.yaml: path", "inversion"); });
  expect_contains(msg, {"req.yaml: path", "rest_to_rest", "derivative 3",
                        "inversion needs "
                        "derivative 4",
                        "order: 9"});
  EXPECT_NO_THROW(require_continuity(*p, 3, "req.yaml: path", "inversion"));
}

// Seed 002's oscillating motion: the closed form y0 + Δ σ + A sin(2π n σ) at a few times, its
// derivatives by central differences, rest at both ends, the step's continuity.
TEST(Oscillation, IsTheStepPlusASineOfTheStep) {
  auto p = parse(
      "path: {type: oscillation, start: [0.7, 0.1, 0.2], end: [0.6, -0.1, 0.3], amplitude: [0.0, "
      "0.05, 0.03], cycles: 2, duration: 2.5}",
      3);
  EXPECT_EQ(p->continuity(), 3);  // order 7 by default, as seed 002's polynomial
  for (double t : {0.3, 1.0, 1.25, 2.2}) {
    const double tau = t / 2.5, s = tau * tau * tau * tau *
                                    (35 - 84 * tau + 70 * tau * tau - 20 * tau * tau * tau);
    const Eigen::MatrixXd y = at(*p, t, 0);
    EXPECT_NEAR(y(0, 0), 0.7 - 0.1 * s, 1e-14);
    EXPECT_NEAR(y(1, 0), 0.1 - 0.2 * s + 0.05 * std::sin(2 * kPi * 2 * s), 1e-14);
    EXPECT_NEAR(y(2, 0), 0.2 + 0.1 * s + 0.03 * std::sin(2 * kPi * 2 * s), 1e-14);
  }
  expect_fd_consistent(*p, {0.2, 0.9, 1.7, 2.4});
  for (int k = 1; k <= 3; ++k) {
    EXPECT_LT(at(*p, 1e-9).col(k).cwiseAbs().maxCoeff(), 1e-6) << k;
    EXPECT_LT(at(*p, 2.5 - 1e-9).col(k).cwiseAbs().maxCoeff(), 1e-6) << k;
  }
  EXPECT_EQ(at(*p, 3.0)(1, 0), -0.1);
  expect_contains(error_of([] {
                    parse("path: {type: oscillation, start: [0], amplitude: [1], duration: 1}", 1);
                  }),
                  {"cycles"});
}

// ------------------------------------------------------------------------------ waypoints

TEST(Waypoints, PassesPointsOnTimeAndRestsDuringDwell) {
  auto p = parse(
      "path: {type: waypoints, points: [[0, 0], [1, 2], [3, -1]], durations: [1, 2], "
      "dwell: 0.5}",
      2);
  EXPECT_DOUBLE_EQ(p->duration(), 3.5);
  EXPECT_EQ(p->continuity(), 4);
  const Eigen::Vector2d p0(0, 0), p1(1, 2), p2(3, -1);
  EXPECT_EQ(at(*p, 0).col(0), p0);
  for (double t : {1.0, 1.2, 1.4999}) {
    Eigen::MatrixXd d = at(*p, t);
    EXPECT_NEAR((d.col(0) - p1).norm(), 0, 1e-14) << t;
    EXPECT_EQ(d.rightCols(kPathMaxOrder).norm(), 0.0) << t;
  }
  EXPECT_NEAR((at(*p, 2.5).col(0) - (p1 + p2) / 2).norm(), 0, 1e-15);  // middle of segment 2
  EXPECT_NEAR((at(*p, 3.5).col(0) - p2).norm(), 0, 1e-15);
  EXPECT_EQ(at(*p, 9).col(0), p2);
  expect_fd_consistent(*p, {0.2, 0.6, 0.97, 1.6, 2.2, 3.3});

  auto q = parse("path: {type: waypoints, points: [[0], [1], [0]], duration: 1.5, order: 7}", 1);
  EXPECT_DOUBLE_EQ(q->duration(), 3.0);
  EXPECT_EQ(q->continuity(), 3);
  EXPECT_NEAR(at(*q, 1.5)(0, 0), 1.0, 1e-15);
  EXPECT_NEAR(at(*q, 0.75)(0, 0), 0.5, 1e-15);
}

// -------------------------------------------------------------------------- planar curves

TEST(Line, SpeedLimitEndpointsAndSmoothness) {
  auto p = parse("path: {type: line, start: [0.1, 0.2], end: [0.5, -0.1], max_speed: 0.2}", 2);
  EXPECT_EQ(p->continuity(), 5);
  const double L = 0.5, v = 0.2, Ta = 0.5;  // default accel_time = min(0.5, L/(3v))
  EXPECT_NEAR(p->duration(), L / v + Ta, 1e-14);
  double vm = max_speed_on_grid(*p);
  EXPECT_LE(vm, v * (1 + 1e-9));
  EXPECT_GE(vm, 0.99 * v);
  EXPECT_EQ(at(*p, 0).col(0), Eigen::Vector2d(0.1, 0.2));
  Eigen::MatrixXd end = at(*p, p->duration());
  EXPECT_NEAR((end.col(0) - Eigen::Vector2d(0.5, -0.1)).norm(), 0, 1e-15);
  EXPECT_EQ(end.rightCols(kPathMaxOrder).norm(), 0.0);
  // Generic times in the ramps and the cruise (away from the junctions, where the 6th
  // derivative jumps and spoils the difference quotient of the 5th).
  expect_fd_consistent(*p, {0.013, 0.21, 0.47, 1.1, 2.0, 2.6, 2.93});
  // Derivatives 0..5 are continuous across the joins (rest/ramp, ramp/cruise, ...): over
  // 2e-12 s derivative 5 may only move by about its rate, the (bounded) 6th derivative ~1e5.
  for (double tj : {0.0, Ta, p->duration() - Ta, p->duration()}) {
    Eigen::MatrixXd a = at(*p, tj - 1e-12, 5), b = at(*p, tj + 1e-12, 5);
    EXPECT_LT((a - b).cwiseAbs().maxCoeff(), 1e-6) << "join at " << tj;
  }
}

TEST(Line, ShortLineLowersCruiseSpeed) {
  auto p =
      parse("path: {type: line, start: [0, 0], end: [0.01, 0], max_speed: 1, accel_time: 0.5}", 2);
  EXPECT_NEAR(p->duration(), 1.0, 1e-15);  // two ramps, no cruise
  EXPECT_NEAR(max_speed_on_grid(*p), 0.01 / 0.5, 1e-12);
  EXPECT_NEAR(at(*p, 1.0)(0, 0), 0.01, 1e-16);
  expect_fd_consistent(*p, {0.1, 0.3, 0.6, 0.9});
}

TEST(Circle, StaysOnRadiusRespectsSpeedAndCloses) {
  auto p = parse(
      "path: {type: circle, center: [0.4, 0.1], radius: 0.3, start_angle: 0.5, max_speed: 0.4}", 2);
  const Eigen::Vector2d c(0.4, 0.1);
  const double R = 0.3;
  EXPECT_EQ(p->continuity(), 5);
  for (int i = 0; i <= 5000; ++i) {
    double t = -0.5 + (p->duration() + 1) * i / 5000.0;
    EXPECT_NEAR((at(*p, t, 0).col(0) - c).norm(), R, 1e-12) << t;
  }
  double vm = max_speed_on_grid(*p);
  EXPECT_LE(vm, 0.4 * (1 + 1e-9));
  EXPECT_GE(vm, 0.99 * 0.4);
  Eigen::Vector2d first = c + R * Eigen::Vector2d(std::cos(0.5), std::sin(0.5));
  EXPECT_NEAR((at(*p, 0).col(0) - first).norm(), 0, 1e-15);
  EXPECT_NEAR((at(*p, p->duration()).col(0) - first).norm(), 0, 1e-14);  // one full turn
  EXPECT_NEAR(p->duration(), 2 * kPi * R / 0.4 + 0.5, 1e-13);
  expect_fd_consistent(*p, {0.05, 0.33, 1.2, 2.5, 4.4, 5.0});

  // Clockwise by a signed angle: ends at start_angle - 3 rad, and moves clockwise.
  auto q = parse("path: {type: circle, center: [0, 0], radius: 0.2, angle: -3, max_speed: 0.1}", 2);
  Eigen::MatrixXd e = at(*q, q->duration());
  EXPECT_NEAR((e.col(0) - 0.2 * Eigen::Vector2d(std::cos(-3.0), std::sin(-3.0))).norm(), 0, 1e-14);
  Eigen::MatrixXd m = at(*q, q->duration() / 2, 1);
  EXPECT_LT(m(0, 0) * m(1, 1) - m(1, 0) * m(0, 1), 0);  // p × ṗ < 0: clockwise
}

TEST(FigureEight, FollowsLemniscateWithinSpeedLimit) {
  auto p = parse("path: {type: figure_eight, center: [0.5, 0], a: 0.2, max_speed: 0.3}", 2);
  EXPECT_EQ(p->continuity(), 5);
  double vm = max_speed_on_grid(*p);
  EXPECT_LE(vm, 0.3 * (1 + 1e-9));
  EXPECT_GE(vm, 0.99 * 0.3);
  // On the curve: with x - cx = a sin φ, y - cy = (a/2) sin 2φ = (x - cx) cos φ, so
  // (y - cy)² = (x - cx)² (1 - (x - cx)²/a²).
  for (int i = 0; i <= 2000; ++i) {
    Eigen::MatrixXd d = at(*p, p->duration() * i / 2000.0, 0);
    double x = d(0, 0) - 0.5, y = d(1, 0);
    EXPECT_NEAR(y * y, x * x * (1 - x * x / 0.04), 1e-15);
  }
  EXPECT_NEAR((at(*p, 0).col(0) - Eigen::Vector2d(0.5, 0)).norm(), 0, 1e-15);
  EXPECT_NEAR((at(*p, p->duration()).col(0) - Eigen::Vector2d(0.5, 0)).norm(), 0, 1e-15);
  expect_fd_consistent(*p, {0.07, 0.3, 1.7, 3.1, p->duration() - 0.2});
}

TEST(PlanarPaths, ADurationGivesThePathThatLongAndTheSameProfileAsItsMaxSpeed) {
  // duration instead of max_speed: the cruise speed that makes the path last exactly that long
  // (a collocation grid's nodes can then carry the path's ends). The same path as the
  // max_speed that gives that duration, to rounding.
  const double L = std::hypot(0.3, 0.1), Ta = 0.15, T = 0.405;
  auto by_t = parse(
      "path: {type: line, start: [0.5, 0.866], end: [0.8, 0.766], duration: 0.405, accel_time: "
      "0.15}",
      2);
  auto by_v = parse("path: {type: line, start: [0.5, 0.866], end: [0.8, 0.766], max_speed: " +
                        num_text(L / (T - Ta), 17) + ", accel_time: 0.15}",
                    2);
  EXPECT_NEAR(by_t->duration(), T, 1e-15);
  EXPECT_NEAR(max_speed_on_grid(*by_t), L / (T - Ta), 1e-9);
  for (double t : {0.05, 0.2, 0.3, 0.4})
    EXPECT_LT((at(*by_t, t, 2) - at(*by_v, t, 2)).cwiseAbs().maxCoeff(), 1e-12) << t;
  // default accel_time min(0.5 s, T/4), as max_speed's L/(3 v): the same path
  auto d4 = parse("path: {type: line, start: [0, 0], end: [0.4, 0], duration: 1.2}", 2);
  auto v4 =
      parse("path: {type: line, start: [0, 0], end: [0.4, 0], max_speed: 0.4444444444444444}", 2);
  EXPECT_NEAR(d4->duration(), 1.2, 1e-15);
  EXPECT_NEAR(v4->duration(), 1.2, 1e-12);
  EXPECT_LT((at(*d4, 0.5, 2) - at(*v4, 0.5, 2)).cwiseAbs().maxCoeff(), 1e-12);
  // a circle and a figure-eight (whose profile runs in its parameter)
  auto c = parse("path: {type: circle, center: [0, 0], radius: 0.2, duration: 2.0}", 2);
  EXPECT_NEAR(c->duration(), 2.0, 1e-15);
  EXPECT_NEAR((at(*c, 2.0, 0).col(0) - Eigen::Vector2d(0.2, 0)).norm(), 0, 1e-14);
  auto e = parse(
      "path: {type: figure_eight, center: [0.5, 0.866], a: 0.12, duration: 1.245, accel_time: "
      "0.2}",
      2);
  EXPECT_NEAR(e->duration(), 1.245, 1e-15);
  const double v8 = 2 * kPi / (1.245 - 0.2) * std::numbers::sqrt2 * 0.12;  // 1.0204 m/s
  EXPECT_LE(max_speed_on_grid(*e), v8 * (1 + 1e-9));
  EXPECT_GE(max_speed_on_grid(*e), 0.99 * v8);
  // what it cannot be
  expect_contains(error_of([] {
                    parse(
                        "path: {type: line, start: [0, 0], end: [1, 0], max_speed: 1, "
                        "duration: 2}",
                        2);
                  }),
                  {"req.yaml", "path.duration", "max_speed", "not both"});
  expect_contains(error_of([] { parse("path: {type: line, start: [0, 0], end: [1, 0]}", 2); }),
                  {"req.yaml", "path", "missing max_speed", "or duration"});
  expect_contains(error_of([] {
                    parse(
                        "path: {type: figure_eight, center: [0, 0], a: 0.1, duration: 0.3, "
                        "accel_time: 0.2}",
                        2);
                  }),
                  {"path.duration = 0.3", "2 accel_time = 0.4 s"});
  expect_contains(
      error_of([] { parse("path: {type: circle, center: [0, 0], radius: 1, duration: -1}", 2); }),
      {"path.duration = -1"});
}

TEST(PlanarPaths, RejectNonPlanarRequests) {
  std::string msg = error_of(
      [] { parse("path: {type: line, start: [0, 0, 0], end: [1, 1, 1], max_speed: 1}", 3); });
  expect_contains(msg, {"req.yaml", "path.type", "line", "2 outputs", "has 3"});
}

// -------------------------------------------------------------------------------- samples

class TempDir {
 public:
  TempDir() {
    dir_ = std::filesystem::temp_directory_path() /
           ("flexinv_test_paths_" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir_);
  }
  ~TempDir() { std::filesystem::remove_all(dir_); }
  std::string path(const std::string& name) const { return (dir_ / name).string(); }
  void write(const std::string& name, const std::string& text) const {
    std::ofstream(path(name)) << text;
  }

 private:
  std::filesystem::path dir_;
};

std::string sine_csv(double t_offset) {
  std::mt19937 rng(12345);
  std::normal_distribution<double> noise(0.0, 1e-3);
  std::ostringstream os;
  os.precision(10);
  os << "# sin(2π·0.5·t) at 200 Hz with noise 1e-3\nt, x\n";
  for (int i = 0; i <= 800; ++i) {
    double t = i / 200.0;
    os << t + t_offset << ", " << std::sin(2 * kPi * 0.5 * t) + noise(rng) << "\n";
  }
  return os.str();
}

TEST(Samples, ReproducesNoisySineAndItsDerivative) {
  TempDir dir;
  dir.write("sine.csv", sine_csv(0.0));
  auto p = parse("path: {type: samples, file: sine.csv}", 1, dir.path("req.yaml"));
  EXPECT_DOUBLE_EQ(p->duration(), 4.0);
  EXPECT_EQ(p->continuity(), 0);  // the sine starts and ends moving
  double worst_value = 0, worst_rate = 0;
  for (int i = 0; i <= 1000; ++i) {
    double t = 0.2 + 3.6 * i / 1000.0;
    Eigen::MatrixXd d = at(*p, t);
    worst_value = std::max(worst_value, std::abs(d(0, 0) - std::sin(kPi * t)));
    worst_rate = std::max(worst_rate, std::abs(d(0, 1) - kPi * std::cos(kPi * t)));
  }
  EXPECT_LT(worst_value, 5e-3);
  EXPECT_LT(worst_rate, 5e-2);
  // Holds the fitted end values outside [0, T].
  EXPECT_EQ(at(*p, -1)(0, 0), at(*p, 0)(0, 0));
  EXPECT_EQ(at(*p, -1).rightCols(kPathMaxOrder).norm(), 0.0);
  EXPECT_EQ(at(*p, 5)(0, 0), at(*p, 4)(0, 0));
  // A larger step: derivative 4 of a spline with 0.02 s knots sums terms of size 1/0.02⁴
  // that cancel, so it carries ~1e-8 absolute rounding, which a 1e-5 step would amplify.
  expect_fd_consistent(*p, {0.5, 1.234, 2.0, 3.3}, 1e-4);

  std::string msg = error_of([&] { require_continuity(*p, 2, "req.yaml: path", ""); });
  expect_contains(msg, {"samples", "derivative 0", "the method needs derivative 2", "rest"});
}

TEST(Samples, ShiftsTimeSelectsColumnsAndHonoursSmoothing) {
  TempDir dir;
  std::ostringstream os;
  os << "time,a,b,c\n";
  for (int i = 0; i < 50; ++i) {
    double t = 10 + 0.1 * i;
    os << t << "," << 2 * (t - 10) << "," << 7 << "," << (t - 10) * (t - 10) << "\n";
  }
  dir.write("d.csv", os.str());
  auto p =
      parse("path: {type: samples, file: d.csv, time_column: time, columns: [c, a], smoothing: 1}",
            2, dir.path("req.yaml"));
  EXPECT_NEAR(p->duration(), 4.9, 1e-12);
  // Quadratics are in the null space of the 4th-difference penalty: reproduced exactly.
  Eigen::MatrixXd d = at(*p, 1.3, 2);
  EXPECT_NEAR(d(0, 0), 1.69, 1e-9);
  EXPECT_NEAR(d(0, 1), 2.6, 1e-8);
  EXPECT_NEAR(d(0, 2), 2.0, 1e-6);
  EXPECT_NEAR(d(1, 0), 2.6, 1e-9);
  EXPECT_NEAR(d(1, 1), 2.0, 1e-8);
}

// --------------------------------------------------------------------------------- errors

TEST(PathErrors, NameFileFieldAndValue) {
  expect_contains(error_of([] {
                    parse("path: {type: rest_to_rest, start: [0], end: [1], duration: -2.5}", 1);
                  }),
                  {"req.yaml", "path.duration", "-2.5", "> 0"});
  expect_contains(error_of([] {
                    parse(
                        "path: {type: rest_to_rest, start: [0, 1, 2], end: [1, 1], "
                        "duration: 1}",
                        2);
                  }),
                  {"req.yaml", "path.start", "[0, 1, 2]", "expected 2 numbers"});
  expect_contains(
      error_of([] { parse("path: {type: waypoints, points: [[0, 0], [1]], duration: 1}", 2); }),
      {"req.yaml", "path.points[1]", "[1]", "expected 2"});
  expect_contains(error_of([] { parse("path: {type: spiral}", 2); }),
                  {"req.yaml", "path.type", "spiral", "rest_to_rest", "waypoints", "line", "circle",
                   "figure_eight", "samples"});
  expect_contains(
      error_of([] { parse("path: {type: line, start: [0, 0], end: [1, 0], speed: 1}", 2); }),
      {"req.yaml", "path", "unknown field 'speed'", "max_speed"});
  expect_contains(error_of([] {
                    parse(
                        "path: {type: rest_to_rest, start: [0], end: [1], duration: 1, "
                        "order: 8}",
                        1);
                  }),
                  {"req.yaml", "path.order", "8", "odd degree 7..17"});
  expect_contains(error_of([] {
                    parse("path: {type: waypoints, points: [[0], [1], [2]], durations: [1]}", 1);
                  }),
                  {"req.yaml", "path.durations", "[1]", "expected 2 durations"});
  expect_contains(error_of([] {
                    parse(
                        "path: {type: circle, center: [0, 0], radius: 0.1, angle: 0, "
                        "max_speed: 1}",
                        2);
                  }),
                  {"req.yaml", "path.angle", "0", "must not be 0"});
}

TEST(PathErrors, SampleFiles) {
  TempDir dir;
  const std::string req = dir.path("req.yaml");
  expect_contains(error_of([&] { parse("path: {type: samples, file: nothere.csv}", 1, req); }),
                  {"req.yaml", "path.file", "nothere.csv", "cannot open"});

  std::string rows = "t,x\n";
  for (int i = 0; i < 12; ++i) rows += std::to_string(i == 7 ? 0.6 : 0.1 * i) + ",1\n";
  dir.write("back.csv", rows);  // row 8 goes back in time: 0.6 after 0.6
  expect_contains(
      error_of([&] { parse("path: {type: samples, file: back.csv}", 1, req); }),
      {"req.yaml", "path.file", "back.csv", "line 9", "data row 8", "0.6", "increase strictly"});

  dir.write("short.csv", "t,x\n0,1\n1,2\n2,3\n");
  expect_contains(error_of([&] { parse("path: {type: samples, file: short.csv}", 1, req); }),
                  {"req.yaml", "path.file", "short.csv", "3 data rows", "at least 10"});

  std::string bad = "t,x,y\n";
  for (int i = 0; i < 12; ++i) bad += std::to_string(i) + "," + (i == 4 ? "abc" : "1") + ",2\n";
  dir.write("bad.csv", bad);
  expect_contains(error_of([&] { parse("path: {type: samples, file: bad.csv}", 2, req); }),
                  {"req.yaml", "path.file", "bad.csv", "line 6", "column 'x'", "'abc'"});
  expect_contains(
      error_of([&] { parse("path: {type: samples, file: bad.csv, columns: [x, z]}", 2, req); }),
      {"req.yaml", "path.columns[1]", "z", "columns present: t, x, y"});
  expect_contains(error_of([&] { parse("path: {type: samples, file: bad.csv}", 1, req); }),
                  {"req.yaml", "path", "2 data columns (x, y)", "1 outputs", "columns:"});
}

}  // namespace
}  // namespace flexinv
