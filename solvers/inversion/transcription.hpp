// Direct transcription of the optimal inversion (`method: optimal`, method_optimal.hpp) by
// Hermite–Simpson collocation in separated form, on the request's grid.
//
// Points p = 0 .. 2(N−1) at t_p = t_start + p h/2 (h = 1/sample_rate): the even ones are the
// N output samples, the odd ones the interval midpoints. At every point the unknowns are
// z_p = [q, v, a, u] (3 nq + nu; a = v̇). Constraints:
//   * the equations of motion at every point:           r(t_p, q_p, v_p, a_p, u_p) = 0
//   * per interval k (nodes p = 2k, 2k+2, midpoint m = 2k+1), Hermite interpolation
//       q_m = (q_k + q_k+1)/2 + h/8 (v_k − v_k+1),   v_m = (v_k + v_k+1)/2 + h/8 (a_k − a_k+1)
//     and Simpson's rule
//       q_k+1 − q_k = h/6 (v_k + 4 v_m + v_k+1),      v_k+1 − v_k = h/6 (a_k + 4 a_m + a_k+1)
//     (order 4 in the states for smooth solutions: tests/test_optimal.cpp measures it);
//   * the servo constraint on the points of the path window [0, T] (or of the whole horizon):
//     for position-level sensors at the acceleration level, ÿ_sel(q_p, v_p, a_p) = ÿ_d(t_p) at
//     every point and y_sel = y_d, ẏ_sel = ẏ_d at the window's first (the position-level form
//     y_sel = y_d at every point is an index-3 DAE for a relative degree 2, whose inputs converge
//     at first order only: 5e-3 off `dae`'s at 1 kHz); velocity or acceleration sensors at the
//     position level;
//   * rest at the start (v = 0, a = 0 as fixed bounds; with r = 0 the elastic coordinates are
//     then at static equilibrium), and at the end unless told otherwise; with hold_ends the
//     outputs rest there on the path's start and end (else anywhere);
//   * optional bounds |u_i| <= u_max (variable bounds), lo <= y_j <= hi on chosen sensors at
//     every point, and |u̇_i| <= r at both ends and the middle of every interval (the input is
//     the quadratic through an interval's node, midpoint and next node, so its rate is linear
//     there and these three bound it everywhere).
// With servo_weight > 0 the servo constraint is soft: w_y (1/T_h) ∫ |y_sel − y_d|² dt over the
// window joins the objective (and the rows above are not imposed).
// Objective: the elastic energy over the horizon, (1/T_h) ∫ ½ qᵀ K_e q dt (seed 002's
// 1/(2T) Σ ∫ k_i (q_M,i − q_L,i)² for joint springs, q_eᵀ K_e q_e / (2T) for beams; K_e is the
// Hessian of the model's elastic energy, which must be quadratic), plus w_u (1/T_h) ∫ |u|² dt,
// w_r (1/T_h) ∫ |u̇|² dt (exact for the quadratic input) and the residual vibration after the
// path w_v (1/T_h) ∫_T^end |y_sel − y_d(T)|² dt; integrals by Simpson's rule on the points.
//
// Derivatives: the Jacobian from the model's forward-mode AD (residual and sensor Jacobians) at
// every point. The Hessian of the Lagrangian is exact: for models whose equations and sensors are
// linear (a QP) only the objective's; for the others with exact_hessian the constraints' too, per
// point from second directional derivatives of the model's Taylor jets (polarisation: H_ij =
// ½ (D²[e_i + e_j] − D²[e_i] − D²[e_j]); for the servo rows y^(L)(q, v, a), L <= 2, of a
// position-level output every block from the q-Hessians of y, ẏ, ÿ — the jet runs along the line
// (s, τ) = (α ε, ε) of the plane of a q-direction s and the time τ, and five α separate the
// coefficient of s²τ^L); without it Ipopt approximates it (limited-memory).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <memory>
#include <optional>
#include <utility>
#include <vector>

#include "problems/request.hpp"
#include "solvers/inversion/nlp.hpp"

namespace flexinv {

/// K_e = ∇² of the model's elastic energy (the objective's ½ qᵀ K_e q), by central differences
/// with unit steps (exact for a quadratic, up to rounding); InputError naming `origin` if the
/// energy is not quadratic.
Mat elastic_stiffness_of(const Model& M, const std::string& origin);

/// The smoothing's rate weights, per input, for `smoothing` = s (docs/requests.md, *Smoothing*):
/// W_i = s C_ii / (2 ω_c²), where C = Σ e_k (Bᵀφ_k)(φ_kᵀB) / ω_k⁴ is the static compliance the
/// inputs see through the elastic modes of the model linearised at (q0, u0) at rest (φ_k mass-
/// normalised, ω_k² its eigenvalue, e_k = φ_kᵀ K_e φ_k its elastic energy), so that ½ Uᵀ C U is
/// the elastic energy a slowly varying input U holds, and ω_c the highest of these modes: an input
/// oscillating at ω pays s (ω/ω_c)² of its elastic energy in smoothing — little within the model's
/// bandwidth, much for the near-impulses outside it. Empty if the inputs reach no elastic mode.
std::vector<double> smoothing_weights(const Model& M, const Mat& K_e, double t0, const Vec& q0,
                                      const Vec& u0, double s);

/// Whether the sensors `sel` are linear in (q, v, a): their Jacobian is the same at two
/// different points.
bool outputs_linear(const Model& M, const std::vector<int>& sel);

/// A bound lo <= y_j <= hi on sensor j at every point of the horizon.
struct SensorBound {
  int sensor = -1;
  double lo = -std::numeric_limits<double>::infinity();
  double hi = std::numeric_limits<double>::infinity();
};

struct TranscriptionSettings {
  bool servo_whole_horizon = false;  ///< servo constraint on [t_start, t_end], not only [0, T]
  bool rest_at_end = true;           ///< v = a = 0 at the last point
  bool hold_ends = true;             ///< y_sel = y_d at the rest points outside the window
  double input_bound = std::numeric_limits<double>::infinity();  ///< |u_i| <= this
  /// Per input, the actuator's saturation limit (the model's actuator_saturation; empty or +inf
  /// where none): |u_i| <= it as well.
  std::vector<double> saturation;
  /// The bound on input i: the smaller of input_bound and its saturation.
  double bound_of(int i) const {
    const size_t k = static_cast<size_t>(i);
    return std::min(input_bound, k < saturation.size() ? saturation[k] : input_bound);
  }
  bool inputs_bounded() const {
    bool any = std::isfinite(input_bound);
    for (double l : saturation) any = any || std::isfinite(l);
    return any;
  }
  double input_rate_bound = std::numeric_limits<double>::infinity();  ///< |u̇_i| <= this
  std::vector<SensorBound> sensor_bounds;
  double effort_weight = 0;  ///< w_u
  double rate_weight = 0;    ///< w_r
  /// Per input, the smoothing's rate weight (added to w_r; empty: none): makes the least
  /// energy well posed (smoothing_weights()).
  std::vector<double> smoothing;
  /// The rate weight of input i: w_r plus its smoothing.
  double rate_of(int i) const {
    const size_t k = static_cast<size_t>(i);
    return rate_weight + (k < smoothing.size() ? smoothing[k] : 0);
  }
  bool has_rate() const {
    bool any = rate_weight > 0;
    for (double w : smoothing) any = any || w > 0;
    return any;
  }
  /// 0: the servo constraint is hard (constraint rows); > 0: soft, the objective's term
  /// w_y (1/T_h) ∫ |y_sel − y_d|² dt over the window instead.
  double servo_weight = 0;
  /// w_v: the residual vibration after the path, w_v (1/T_h) ∫_T^end |y_sel − y_d(T)|² dt.
  double vibration_weight = 0;
  /// Nonlinear models: the exact Hessian of the Lagrangian (else Ipopt's limited-memory one).
  bool exact_hessian = false;
};

/// The second derivatives of a point's quadratic form that can be nonzero: the diagonal entries
/// to evaluate and the pairs (i > j) off the diagonal (HermiteSimpson::point_hessian).
struct HessianPattern {
  std::vector<int> diagonal;
  std::vector<std::pair<int, int>> pairs;
};

class HermiteSimpson final : public SparseNlp {
 public:
  /// The grid is the request's; the start is rest until set_start().
  HermiteSimpson(const Request& req, const TranscriptionSettings& settings);

  int nq() const { return n_; }
  int nu() const { return m_; }
  int block() const { return 3 * n_ + m_; }
  int points() const { return P_; }
  double point_time(int p) const { return t0_ + 0.5 * h_ * p; }
  double step() const { return h_; }
  /// Offsets of q, v, a, u of point p in x.
  int at(int p) const { return p * block(); }
  const Mat& elastic_stiffness() const { return K_; }
  /// Points on which the servo constraint holds.
  bool servo_at(int p) const;

  /// Free unknowns (those not fixed by the rest) minus equality constraints: 0 when the servo
  /// constraint over the whole horizon determines the motion (a unique inverse).
  int degrees_of_freedom() const;

  const TranscriptionSettings& settings() const { return s_; }
  /// Drops the input, input-rate and sensor bounds (a unique inverse is solved without them
  /// and then checked against them).
  void relax_inequalities();
  /// Whether the problem has inequalities (bounds other than the rest's fixed values).
  bool has_inequalities() const;

  /// The initial guess (the rigid inverse at every point, if it has one; else rest).
  void set_start(const Mat& rows) { start_ = rows; }

  int variables() const override { return P_ * block(); }
  int constraints() const override { return rows_ + ineq_rows_; }
  void bounds(Vec& x_l, Vec& x_u, Vec& g_l, Vec& g_u) const override;
  void start(Vec& x) const override;
  double objective(const Vec& x) const override;
  void gradient(const Vec& x, Vec& grad) const override;
  void constraint_values(const Vec& x, Vec& g) const override;
  void jacobian_structure(std::vector<int>& rows, std::vector<int>& cols) const override;
  void jacobian_values(const Vec& x, double* values) const override;
  bool is_qp() const override { return linear_ && sensors_linear_; }
  bool has_hessian() const override { return is_qp() || s_.exact_hessian; }
  /// A QP's objective scaled up to 1e6 / (its largest Hessian entry): the elastic energy's
  /// curvature along slow motions outside the window is far below its largest, and at scale 1
  /// MUMPS' inertia test takes it for zero, so that Ipopt regularises the Hessian and takes
  /// several iterations (OSU tip: 3 at 1, 1 at 1e5-1e6; at 1e12, with the smoothing's rate
  /// term, MUMPS' solves lost 1e-7 and the TEMSRAD tip took 122). With the limited-memory
  /// Hessian (nonlinear models) scaling stalls the quasi-Newton updates (500 iterations): 1 there.
  double objective_scaling() const override;
  void hessian_structure(std::vector<int>& rows, std::vector<int>& cols) const override;
  void hessian_values(const Vec& x, double sigma, const Vec& lambda, double* values) const override;

  /// The input's rate at the start, middle and end of interval k (l = 0, 1, 2), input i.
  double input_rate(const Vec& x, int k, int l, int i) const;

  /// The elastic-energy objective alone, (1/T_h) ∫ ½ qᵀ K_e q dt, of point values (one row per
  /// point, the layout of x).
  double elastic_objective(const Vec& x) const;
  /// Simpson weight of point p (∫ f dt ≈ Σ w_p f_p).
  double weight(int p) const;

 private:
  const Request& req_;
  TranscriptionSettings s_;
  int n_, m_, P_, rows_ = 0, servo_rows_ = 0;
  int ineq_rows_ = 0;  ///< sensor-bound and input-rate rows, after the equalities
  double t0_, h_, horizon_;
  bool linear_, sensors_linear_, acceleration_level_ = false;
  Mat K_;
  Mat start_;
  std::vector<int> servo_point_;          ///< the points with a servo constraint, in row order
  std::vector<int> servo_lo_, servo_hi_;  ///< the derivative orders constrained there
  std::vector<int> servo_row_;            ///< the first row of each servo point's rows
  /// The model the servo rows evaluate: a copy with the outputs as its only sensors where the
  /// model can make one (a multibody's other sensors close its loops again at higher levels),
  /// else the request's model; servo_index_[j] is output j among its sensors.
  std::shared_ptr<const Model> servo_model_;
  std::vector<int> servo_index_;
  /// The exact Hessian of the Lagrangian's part at point p (block() × block(), symmetric), the
  /// objective's without the rate term; nonlinear models.
  void point_hessian(const Vec& x, int p, double sigma, const Vec& lambda, Mat& H) const;
  /// Its structural sparsity per part (equations of motion, position-level sensors), probed at
  /// the first call (calls are not concurrent); the servo rows at the acceleration level: every
  /// pair of q-directions.
  mutable std::optional<HessianPattern> residual_pattern_, sensor_pattern_, servo_pattern_;
  /// The objective's tracking terms w (1/T_h) ∫ |y_sel − y_d(t')|² dt: the soft servo (the
  /// window's points, t' = t) and the residual vibration (after the window, t' = T).
  struct Tracked {
    int point;
    double weight, target_time;
  };
  std::vector<Tracked> tracked_;
  std::vector<int> soft_cols_;  ///< columns (of q, v, a) the selected sensors depend on
  /// y_sel − y_d(t') and its Jacobian (m × 3nq) at a tracked point.
  void soft_residual(const Vec& x, const Tracked& tp, Vec& e, Mat* J) const;
  /// The input's rate at the start, middle and end of interval k from its three values:
  /// u̇ = D (u_k, u_m, u_k+1) (rows of D).
  std::array<std::array<double, 3>, 3> rate_rows() const;
  /// ∫ over one interval of u̇² = cᵀ Q c for c = (u_k, u_m, u_k+1) (Simpson, exact here).
  std::array<std::array<double, 3>, 3> rate_quadratic() const;
};

}  // namespace flexinv
