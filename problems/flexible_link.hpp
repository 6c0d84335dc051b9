// Single flexible link on a pinned hub, planar, no gravity (seed 003, seed 004).
//
// State layout: q = [θ, η_1 … η_n]  (θ hub angle [rad], η_i modal coordinates [m]), v = q̇.
// Deflection in the body frame clamped at the hub: w(x, t) = Σ φ_i(x) η_i(t), with φ_i the nodal
// parts of the first n flexible modes of the FE beam on a pinned hub with J_hub, m_tip, J_tip
// attached (problems/beam_fe.hpp). Linear equations of motion
//
//     M q̈ + D q̇ + K q = e_θ τ,     M = Tᵀ M_FE T,  K = Tᵀ K_FE T,  T = diag(1, Φ),
//
// D gives every flexible mode of (M, K) the damping ratio ζ and the rigid mode none. Terms of
// second order in the deflection are neglected (consistent with linear beam theory; centrifugal
// effects would need geometric stiffening). Sensors: hub_angle θ, hub_velocity θ̇, tip_deflection
// w(L), tip_angle θ + w(L)/L, strain (h/2) ∂²w/∂x² at x, tip_acceleration L θ̈ + ẅ(L).
#pragma once

#include "problems/beam_fe.hpp"
#include "problems/model.hpp"

namespace flexinv {

struct FlexibleLinkParams {
  BeamProperties beam;  ///< E, I, rho, L, elements
  double J_hub = 0;     ///< [kg m^2]
  double m_tip = 0;     ///< [kg]
  double J_tip = 0;     ///< [kg m^2]
  double zeta = 0;      ///< modal damping ratio [-]
  double h = 0;         ///< beam thickness for surface strain [m]
  int modes = 1;
  std::string name = "flexible_link";
  std::string input = "tau";
  std::vector<Sensor> sensors;
};

/// Quasi-static modal truncation error: the elastic response to a steady hub angular
/// acceleration computed with the kept modes vs the full FE model.
struct TruncationEntry {
  std::string sensor;
  double full = 0;       ///< full FE value per unit angular acceleration (elastic part)
  double reduced = 0;    ///< with the kept modes
  double rel_error = 0;  ///< |reduced − full| / |full|
};

class FlexibleLink : public ModelT<FlexibleLink> {
 public:
  explicit FlexibleLink(FlexibleLinkParams p);

  const FlexibleLinkParams& params() const { return p_; }
  const BeamFE& fe() const { return fe_; }
  const Mat& M() const { return M_; }
  const Mat& D() const { return D_; }
  const Mat& K() const { return K_; }
  const Mat& shapes() const { return Phi_; }  ///< nodal shapes, ndof × n
  /// Natural frequencies of the flexible modes [rad/s] (of the reduced model, = FE pinned ones).
  const Vec& omega() const { return omega_; }
  /// Total inertia about the hub with the beam rigid [kg m^2].
  double rigid_inertia() const { return M_(0, 0); }
  /// Row vector c with w^(k)(x) = c · η.
  Eigen::RowVectorXd deflection_row(double x, int k) const;

  std::vector<TruncationEntry> truncation() const;

  template <class S>
  void residual_t(double t, const S* q, const S* v, const S* a, const S* u, S* r) const;
  template <class S>
  void outputs_t(const S* q, const S* v, const S* a, S* y) const;

  std::vector<ModelParameter> parameters() const override;
  std::shared_ptr<Model> with_parameters(
      const std::vector<std::pair<std::string, double>>& values) const override;
  /// The beam (the only spring, whatever the input).
  std::optional<Spring> spring(int input) const override;

  bool is_linear() const override { return true; }
  Mat mass_matrix(const Vec&) const override { return M_; }
  double kinetic_energy(const Vec& q, const Vec& v) const override;
  double potential_energy(const Vec& q) const override;
  double elastic_energy(const Vec& q) const override;
  Mat rigid_embedding() const override;

 private:
  FlexibleLinkParams p_;
  BeamFE fe_;
  Mat Phi_, M_, D_, K_;
  Vec omega_;
  // Per-sensor linear maps y = Cq q + Cv v + Ca a (all sensors of this model are linear).
  Mat Cq_, Cv_, Ca_;
};

}  // namespace flexinv
