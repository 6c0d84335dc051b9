// Reference paths: the output trajectory y(t) that feedforward inversion must reproduce.
//
// Inverting a flexible arm needs the output and several of its time derivatives (the elastic
// modes raise the relative degree, so y, ẏ, ..., y^(r) enter the inverse), and those derivatives
// must be continuous on the whole real line, including the rest before t = 0 and after the end,
// or the inverse input jumps. Every path therefore returns exact derivatives 0..kPathMaxOrder
// (Taylor jets, problems/jet.hpp) and reports how many of them are continuous.
//
// Path types (request key `type:`), all in SI units:
//  rest_to_rest  y(t) = y0 + (y1 - y0)·σ(t/T) with the polynomial smooth step
//                  σ7(τ) = 35τ⁴ - 84τ⁵ + 70τ⁶ - 20τ⁷                 (σ' = 140 τ³(1-τ)³)
//                  σ9(τ) = 126τ⁵ - 420τ⁶ + 540τ⁷ - 315τ⁸ + 70τ⁹      (σ' = 630 τ⁴(1-τ)⁴)
//                whose derivatives 1..3 resp. 1..4 vanish at τ = 0 and 1: C³ resp. C⁴ on ℝ;
//                in general `order: 2p+1` (p = 3..8) is the step
//                  σ(τ) = τ^{p+1} Σ_{j=0..p} C(p+j, j)(1−τ)^j,  C^p on ℝ,
//                for inversions whose relative degree exceeds 4 (spring chains).
//  oscillation   seed 002's motion: y0 + (y1 - y0)·σ(t/T) + A·sin(2π n σ(t/T)), as smooth as σ.
//  waypoints     rest-to-rest segments through a list of points, with an optional dwell.
//  line, circle, figure_eight (planar, 2 outputs)
//                the arc length (for figure_eight the curve parameter φ) follows a speed
//                profile: v(t) = v_c·σ9(t/T_a) while ramping up for T_a, v_c while cruising, the
//                mirror image while ramping down. σ9' vanishes to 4th order at both ends of the
//                ramp, so v is C⁴ and the position C⁵ on ℝ. If the length L is below v_max·T_a the
//                cruise speed drops to v_c = L/T_a (no cruise), with the same smoothness. The
//                peak acceleration is (630/256)·v_c/T_a ≈ 2.46·v_c/T_a. Default
//                T_a = min(0.5 s, L/(3·v_max)): each ramp then takes at most a quarter of the
//                motion time and at most half a second.
//                figure_eight is the lemniscate of Gerono x = cx + a sin φ, y = cy + (a/2) sin 2φ,
//                with |dp/dφ|² = a²(cos²φ + cos²2φ) <= 2a², so φ̇_max = v_max/(√2·a) keeps the
//                planar speed <= v_max (attained at the centre crossings).
//  samples       measured or designed samples from a CSV file, fitted per coordinate by a
//                P-spline (Eilers & Marx 1996): degree-7 B-splines on uniform knots (one knot
//                interval per ~4 samples, at most 400 coefficients; degree 7 keeps derivatives
//                up to 6 continuous) minimising Σ_s (y_s - f(t_s))² + λ·||Δ⁴c||², with Δ⁴ the
//                4th-order difference of the coefficients. `smoothing:` is this λ (the
//                coefficients carry the data's units, so λ is a pure number); by default λ
//                minimises the generalised cross-validation score
//                  GCV(λ) = m·RSS(λ) / (m - tr H(λ))²,  tr H = tr((BᵀB + λDᵀD)⁻¹ BᵀB),
//                over a log grid (8 points per decade), separately for every coordinate. Path
//                time 0 is the first sample; before it and after the last sample the path holds
//                the fitted end values, so it is continuous only up to the order k for which
//                the fitted derivatives 1..k at both ends are below 1e-9·max|y|/T^k (usually 0).
#pragma once

#include <Eigen/Dense>
#include <memory>
#include <string>

#include "problems/yaml_field.hpp"

namespace flexinv {

constexpr int kPathMaxOrder = 8;  // derivatives 0..8 are available from every path

class Path {
 public:
  virtual ~Path() = default;
  virtual int dim() const = 0;  ///< number of coordinates (= number of model outputs)
  /// The path runs on [0, duration]; before 0 it rests at its start, after duration at its end
  /// (all derivatives 0).
  virtual double duration() const = 0;
  /// out(i, k) = k-th time derivative of coordinate i at t, k = 0..max_order
  /// (0 <= max_order <= kPathMaxOrder, else std::invalid_argument); out is resized.
  virtual void eval(double t, int max_order, Eigen::MatrixXd& out) const = 0;
  /// Highest derivative order that is continuous on the whole real line (incl. the rest
  /// before and after).
  virtual int continuity() const = 0;
  virtual std::string describe() const = 0;  ///< one line, for summaries
};

/// Parses a path description. `field` is the `path:` node of a request file; `dim` is the number
/// of coordinates expected (the request's output count) and every point's length is checked
/// against it. Relative CSV file names are resolved against the directory of field.file().
/// Rejects bad input with an InputError naming the file, field, value and expectation.
std::unique_ptr<Path> parse_path(const Field& field, int dim);

/// Checks that a path is smooth enough for a method. Throws InputError
///   "<where>: path of type X is continuous only up to derivative k; <why> needs derivative m
///    (<what to change>)"
/// when p.continuity() < needed. `why` names the method ("stable inversion of a 2-link arm");
/// empty means "the method".
void require_continuity(const Path& p, int needed, const std::string& where,
                        const std::string& why);

}  // namespace flexinv
