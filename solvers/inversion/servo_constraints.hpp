// Servo constraints: the prescribed sensors y_sel(q, v, a) must follow the path y_d(t).
//
// In first-order form x = [q; v], with the input held constant over an instant, the motion from x
// is the Taylor series q(τ) = Σ q_k τ^k of the equations of motion M(q) q̈ = f(q, q̇) + B u. Its
// coefficients follow order by order from the residual evaluated on Taylor jets
// (problems/jet.hpp): the residual's coefficient k is linear in the acceleration coefficient α_k
// with matrix M(q_0), so
//
//     α_k = −M(q_0)⁻¹ r_k(α_0..α_{k−1}, α_k = 0),   q_{k+2} = α_k / ((k+1)(k+2)),
//
// one model evaluation per order. The sensors evaluated on these jets give the output derivatives
// y^(k)(x, u) exactly (no symbolic differentiation, no difference quotients), and the same code on
// dual-number jets (Dual<Jet>) gives their exact Jacobians with respect to x and u.
//
// The relative degree r_i of output i is the lowest k at which y_i^(k) depends on u. The servo
// constraints then split into
//
//     φ_{i,k}(t, x)    = y_i^(k)(x)    − y_d,i^(k)(t) = 0,   k = 0..r_i − 1    (p = Σ r_i
//     equations) ψ_i(t, x, u)     = y_i^(r_i)(x,u) − y_d,i^(r_i)(t) = 0                    (m
//     equations, u)
//
// — the derivative array of the servo constraint up to the relative degree, i.e. the hidden
// constraints of the index-(r+1) DAE made explicit. ∂ψ/∂u is the decoupling matrix; it must be
// invertible (well-defined vector relative degree).
#pragma once

#include <memory>
#include <vector>

#include "problems/model.hpp"
#include "solvers/numerics/small_lu.hpp"

namespace flexinv {

/// Highest relative degree the Taylor machinery serves (Taylor8 jets).
constexpr int kMaxRelativeDegree = 8;

class ServoConstraints {
 public:
  /// Detects the vector relative degree at the state x = [q; v] with input u (throws
  /// InfeasibleError if an output does not depend on the inputs up to order kMaxRelativeDegree, or
  /// the decoupling matrix is singular).
  ServoConstraints(std::shared_ptr<const Model> model, std::vector<int> outputs, const Vec& x,
                   const Vec& u);

  const Model& model() const { return *model_; }
  int nx() const { return 2 * model_->nq(); }
  int m() const { return static_cast<int>(out_.size()); }
  int p() const { return p_; }  ///< number of state constraints φ
  const std::vector<int>& relative_degrees() const { return rel_; }
  int max_relative_degree() const { return rmax_; }

  /// By-products of one evaluation at (x, u): the accelerations there and the factorised mass
  /// matrix they were solved with (empty when the outputs need no accelerations: relative
  /// degree plus sensor level at most 1).
  struct Instant {
    Vec a;
    SmallLU M;
    /// Where M was factorised, and the accelerations of the last evaluation that computed them
    /// (kept when `a` is cleared): a next evaluation within 1e-6 of qM refines α_0 from them on
    /// these factors instead of forming M(q) again (depth 1; the others need the exact M).
    Vec qM, a_last;
  };
  /// Output derivatives: D(i, k) = y_i^(k)(x, u), k = 0..r_i (columns beyond r_i are zero).
  using Derivatives = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxCoordinates,
                                    kMaxRelativeDegree + 1>;
  /// States and inputs: any contiguous vector (a segment of a larger one is not copied).
  using In = const Eigen::Ref<const Vec>&;
  Derivatives output_derivatives(In x, In u, Instant* at = nullptr) const;
  /// [φ; ψ] (p + m) for the path derivatives Yd(i, k) = y_d,i^(k)(t), k = 0..max relative degree.
  Vec residual(const Mat& Yd, In x, In u, Instant* at = nullptr) const;
  /// The same into r (p + m entries; no allocation).
  void residual(const Mat& Yd, In x, In u, Eigen::Ref<Vec> r, Instant* at = nullptr) const;
  /// Jacobian of [φ; ψ] with respect to [x; u]: (p + m) × (nx + m), exact (dual jets).
  Mat jacobian(const Vec& x, const Vec& u) const;
  /// The same by the chain rule where the outputs see the accelerations α_0 only (depth 1,
  /// second_degree(): position outputs of relative degree 2): y^(k)(x, α_0) with α_0 = a(x, u)
  /// from r(q, v, a, u) = 0, so J = ∂Y/∂x + ∂Y/∂α_0 · ∂α_0/∂(x, u), ∂α_0/∂(x, u) = −R_a⁻¹
  /// [R_q R_v R_u] from the residual's Jacobians at (x, a, u), which the caller has: one dual
  /// pass of the sensors per column instead of one of the equations of motion and one of the
  /// sensors. `a` must be α_0(x, u) (a consistent point). Empty (use the other) for other depths.
  Mat jacobian(const Vec& x, const Vec& a, const Mat& Rq, const Mat& Rv, const Mat& Ra,
               const Mat& Ru) const;

  // --- the joint form (ServoInverse's samples) -------------------------------------------------
  // The acceleration coefficients α = [α_0; …; α_{d−1}] (d = depth(), n each, column-stacked) as
  // unknowns beside x and u, and the motion's residual coefficients r_0..r_{d−1} as equations
  // beside φ and ψ:
  //     G(x, u, α) = [φ; ψ; r_0; …; r_{d−1}]   (p + m + n d),
  // zero exactly where [φ; ψ](x, u) = 0 and α are the motion's coefficients at (x, u). One
  // evaluation is one pass of the residual along the motion on jets of degree d (plain numbers
  // for d = 1, degree 8 beyond 3) and one pass of the sensors: no mass matrix and no pass per
  // order, which residual() needs to eliminate α.
  /// Acceleration coefficients computed: d (0 if the outputs need no accelerations).
  int depth() const { return depth_; }
  /// G into g (p + m + n d entries; no allocation). Throws std::invalid_argument for other sizes
  /// of alpha (n d) or g.
  void joint_residual(const Mat& Yd, In x, In u, In alpha, Eigen::Ref<Vec> g) const;
  /// The α that residual() eliminates at (x, u) (n d; plain jets), with the factorised mass
  /// matrix in `at` if given.
  Vec motion_coefficients(In x, In u, Instant* at = nullptr) const;

 private:
  /// The acceleration coefficients α_0..α_{depth−1} of the motion (column k: α_k).
  using Alpha =
      Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxCoordinates, kMaxRelativeDegree>;
  /// Sensor jets at (x, u), directional derivatives along (dx, du) if dual. `mass`: M(q_0)
  /// already factorised (else it is factorised here, into `at` if given). `alpha`: plain jets
  /// write the coefficients there; dual jets read them (the values of the same point), which
  /// leaves one pass per order for the dual parts instead of two.
  template <class SR, class SO>
  void jets(In x, In u, const Vec* dx, const Vec* du, SO* y, Instant* at = nullptr,
            const SmallLU* mass = nullptr, Alpha* alpha = nullptr) const;
  /// Column c of the Jacobian of [φ; ψ] from the sensors' dual jets along that column.
  template <class SO>
  void jacobian_column(Mat& J, int c, const SO* Y) const;
  /// The acceleration coefficients at (x, u) by plain jets (and M(q)'s factors in `at`).
  Alpha coefficients(In x, In u, Instant* at) const;
  /// Calls f(S{}) with the plain jet type S of the degree the sensors need here.
  template <class F>
  void with_sensor_degree(F&& f) const;
  /// Output derivatives from the sensors' plain jets Y (D(i, k) = y_i^(k)).
  template <class SO>
  Derivatives derivatives_of(const SO* Y) const;
  /// [φ; ψ] from the output derivatives D (the first p + m entries of r).
  void servo_rows(const Derivatives& D, const Mat& Yd, Eigen::Ref<Vec> r) const;
  /// Jets of degree 4 suffice for the sensors (and degrees 2, 3 for the equations of motion).
  bool low_degree() const { return depth_ <= 3 && rmax_ <= 4; }
  /// Degree 3 suffices (relative degree 3, position outputs: an elastic-joint arm with joint
  /// damping): sensor jets of degree 3 cost two thirds of degree 4's.
  bool third_degree() const { return depth_ <= 2 && rmax_ <= 3; }
  /// Degree 2 suffices (relative degree 2 at most, accelerations of order 0 only: position
  /// outputs of rigid arms, the lambda robot's end-effector): the sensors' jets and their
  /// Jacobian's dual jets at degree 2, not 3 and 4.
  bool second_degree() const { return depth_ <= 1 && rmax_ <= 2; }
  std::shared_ptr<const Model> model_;
  std::vector<int> out_, rel_;
  int p_ = 0, rmax_ = 0, depth_ = 0;  // depth: acceleration coefficients computed
};

/// The rest state on the path's start: q and u with r(t, q, 0, 0, u) = 0 and y_sel(q) = y_d.
/// Newton from `guess` (the model's initial configuration keeps the branch, e.g. elbow up).
/// Throws InfeasibleError naming y_d if there is none (out of reach, singular).
struct RestState {
  Vec q, u;
};
RestState rest_state(const Model& model, const std::vector<int>& outputs, double t, const Vec& y_d,
                     const Vec& guess);

}  // namespace flexinv
