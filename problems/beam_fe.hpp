// Euler–Bernoulli beam by finite elements, in the floating frame of reference.
//
// The beam lies along the x axis of a body frame that is clamped at the joint (x = 0): the
// transverse deflection w(x, t) is measured from the line through the joint at the joint angle, so
// w(0) = w'(0) = 0. Cubic Hermite elements, nodal unknowns (w_k, w'_k) for nodes k = 1..Ne:
//
//   kinetic energy of a beam rotating at rate ω about x = 0 (terms up to first order in w):
//     T = ½ J0 ω² + ω bᵀẇ + ½ ẇᵀ M_ww ẇ,     J0 = ∫ρx²dx,  b = ∫ρ x N dx,  M_ww = ∫ρ N Nᵀ dx
//   strain energy   V = ½ wᵀ K_ww w,          K_ww = ∫EI N'' N''ᵀ dx
//
// with N(x) the Hermite shape functions. Modes are those of the *constrained* problem: the beam on
// a pinned hub of inertia J_hub with a tip mass m_tip and tip rotary inertia J_tip attached,
// unknowns [θ, w_nodal]. Their nodal parts (the deflection shapes in the clamped body frame) form
// the Ritz basis w(x, t) = Σ φ_i(x) η_i(t); together with θ this basis contains the exact FE
// eigenvectors, so the reduced model reproduces the FE frequencies of the pinned system exactly.
#pragma once

#include <Eigen/Dense>
#include <vector>

namespace flexinv {

struct BeamProperties {
  double E = 0;    ///< Young modulus [Pa]
  double I = 0;    ///< second moment of area [m^4]
  double rho = 0;  ///< mass per length [kg/m]
  double L = 0;    ///< length [m]
  int elements = 24;
};

/// Inertia attached to the beam when its modes are computed.
struct BeamAttachments {
  double J_hub =
      0;  ///< rotary inertia at the pinned hub [kg m^2] (infinite = clamped: use clamped())
  double m_tip = 0;  ///< point mass at x = L [kg]
  double J_tip = 0;  ///< rotary inertia at x = L [kg m^2]
};

class BeamFE {
 public:
  explicit BeamFE(const BeamProperties& p);

  const BeamProperties& properties() const { return p_; }
  int ndof() const { return 2 * p_.elements; }
  const Eigen::MatrixXd& M_ww() const { return Mww_; }
  const Eigen::MatrixXd& K_ww() const { return Kww_; }
  const Eigen::VectorXd& b() const { return b_; }  ///< ∫ρ x N dx
  const Eigen::VectorXd& a() const { return a_; }  ///< ∫ρ N dx
  double mass() const { return p_.rho * p_.L; }
  double first_moment() const { return 0.5 * p_.rho * p_.L * p_.L; }  ///< ∫ρ x dx
  double J0() const { return p_.rho * p_.L * p_.L * p_.L / 3.0; }     ///< ∫ρ x² dx

  /// Row vector of the k-th x-derivative of the shape functions at x (k = 0..3), so that
  /// w^(k)(x) = shape(x, k) · w_nodal.
  Eigen::RowVectorXd shape(double x, int k) const;

  /// Full matrices of the pinned problem, unknowns [θ, w_nodal].
  void pinned_matrices(const BeamAttachments& att, Eigen::MatrixXd& M, Eigen::MatrixXd& K) const;

  /// Natural frequencies [rad/s] of the pinned problem (first is the rigid mode, ≈ 0), ascending.
  Eigen::VectorXd pinned_frequencies(const BeamAttachments& att) const;
  /// Natural frequencies [rad/s] of the beam clamped at x = 0 (tip attachments kept).
  Eigen::VectorXd clamped_frequencies(const BeamAttachments& att) const;

  /// The first n flexible modes of the pinned problem as deflection shapes (columns, ndof × n),
  /// normalised so that φᵢᵀ M_ww φᵢ = ρL (η then has the size of a deflection in metres), with the
  /// sign chosen so that the tip deflection is positive. `omega` receives the frequencies [rad/s].
  Eigen::MatrixXd pinned_mode_shapes(const BeamAttachments& att, int n,
                                     Eigen::VectorXd* omega = nullptr) const;
  /// The same for the beam clamped at x = 0 (tip attachments kept; J_hub plays no part): the
  /// cantilever's shapes, whose root curvature is that of a link on a joint held by its drive.
  Eigen::MatrixXd clamped_mode_shapes(const BeamAttachments& att, int n,
                                      Eigen::VectorXd* omega = nullptr) const;

 private:
  BeamProperties p_;
  Eigen::MatrixXd Mww_, Kww_;
  Eigen::VectorXd a_, b_;
};

}  // namespace flexinv
