// Planar serial arm with n links; each link rigid or flexible, each joint rigid or elastic.
//
// State layout, joint by joint i = 1..n:
//   θ_i        joint angle, link side, relative to the previous link's tip frame [rad]
//   θ_m,i      motor angle, motor side [rad]             (elastic joints only)
//   η_i,1..k   modal coordinates of link i [m]          (flexible links only)
// v = q̇. The frame of link i has angle φ_i = Σ_{j≤i} θ_j + Σ_{j<i} w_j'(L_j) and its origin at the
// tip of link i−1, so tip slopes of flexible links rotate everything outboard.
//
// Equations of motion from Lagrange's equations,
//   r_i = d/dt ∂T/∂v_i − ∂T/∂q_i + ∂V/∂q_i + ∂R/∂v_i − (B u)_i,
// T kinetic energy, V = elastic + gravity potential, R Rayleigh dissipation function. The
// gradients of T − V_g come from a hand-written reverse sweep of the kinematic walk (its adjoint)
// evaluated on a time-dual scalar, so that one sweep gives d/dt ∂T/∂v as well (problems/dual.hpp);
// tests check it against nested forward-mode duals of the energies.
//   * rigid link: mass m, centre of mass at distance c on the link axis, inertia I_c about it;
//   * flexible link: Euler–Bernoulli beam in its floating frame (problems/beam_fe.hpp), shapes of
//     the clamped-free beam (the cantilever) with everything outboard lumped at its tip; terms of
//     second order in the deflection are dropped from T (linear beam theory, no geometric
//     stiffening);
//   * elastic joint (Spong): motor rotor with inertia J_m and viscous friction B_m, gear ratio N
//     (motor angle / link angle), spring k and damper d on the deflection θ_m/N − θ: the rotor's
//     kinetic energy is ½ J_m θ̇_m² alone (its mass belongs to the links);
//   * rigid joint: a motor of inertia J_m through gear N adds ½ J_m N² θ̇², torque N τ on θ;
//   * payload point mass m_p with inertia J_p at the arm tip; gravity g along −y (0 = horizontal).
// Input u_i is the motor torque of joint i [N m] (motor side).
#pragma once

#include <memory>

#include "problems/beam_fe.hpp"
#include "problems/model.hpp"

namespace flexinv {

struct ArmLink {
  double length = 1;
  bool flexible = false;
  // rigid link
  double mass = 0;     ///< [kg]
  double com = 0;      ///< distance of the centre of mass from the joint [m]
  double inertia = 0;  ///< about the centre of mass [kg m^2]
  // flexible link
  BeamProperties beam;
  int modes = 0;
  double zeta = 0;
  double h = 0;  ///< thickness, for strain [m]
};

struct ArmJoint {
  bool elastic = false;
  double stiffness = 0;      ///< [N m/rad]
  double damping = 0;        ///< spring damper [N m s/rad]
  double motor_inertia = 0;  ///< rotor [kg m^2]
  double motor_viscous = 0;  ///< rotor viscous friction [N m s/rad]
  double gear_ratio = 1;     ///< motor angle / link angle
  double mass = 0;           ///< point mass at the joint (actuator housing) [kg]
};

struct SerialArmParams {
  std::string name = "serial_arm";
  double gravity = 0;  ///< [m/s^2] along −y
  std::vector<ArmLink> links;
  std::vector<ArmJoint> joints;
  double payload_mass = 0, payload_inertia = 0;
  std::vector<std::string> inputs;
  std::vector<Sensor> sensors;
  std::vector<std::pair<std::string, double>> initial;  ///< coordinate name → value
};

class SerialArm : public ModelT<SerialArm> {
 public:
  explicit SerialArm(SerialArmParams p);
  const SerialArmParams& params() const { return p_; }
  int links() const { return static_cast<int>(p_.links.size()); }
  int theta_index(int i) const { return idx_theta_[i]; }
  int motor_index(int i) const { return idx_motor_[i]; }  ///< −1 for rigid joints
  int eta_index(int i) const { return idx_eta_[i]; }      ///< −1 for rigid links
  /// Natural frequencies [rad/s] of the clamped modes of flexible link i (empty for rigid).
  const Vec& link_omega(int i) const { return flex_[i].omega; }

  template <class S>
  void residual_t(double t, const S* q, const S* v, const S* a, const S* u, S* r) const;
  /// Along a motion (Model::residual_along): the same sweep on the time jets alone, d/dt ∂L/∂v
  /// by shifting the jet's coefficients.
  template <class J>
  void residual_along_t(double t, const J* q, const J* v, const J* a, const J* u, J* r) const;
  template <class S>
  void outputs_t(const S* q, const S* v, const S* a, S* y) const;

  /// The joints' springs, dampers, motors and masses and the rigid links' masses and inertias
  /// (serial_arm_parameters.cpp); names as in the file: joints[0].stiffness, links[1].mass.
  std::vector<ModelParameter> parameters() const override;
  std::shared_ptr<Model> with_parameters(
      const std::vector<std::pair<std::string, double>>& values) const override;
  /// The spring of the elastic joint input k drives (none for a rigid joint).
  std::optional<Spring> spring(int input) const override;

  /// M_ij = ∂²T/∂v_i∂v_j: one reverse sweep per column (∂T/∂v = M(q) v at v = e_j).
  Mat mass_matrix(const Vec& q) const override;
  double kinetic_energy(const Vec& q, const Vec& v) const override;
  double potential_energy(const Vec& q) const override;
  double elastic_energy(const Vec& q) const override;
  Mat rigid_embedding() const override;

  /// Kinetic energy and gravity potential, and the elastic energy and dissipation function, as
  /// templates: what the equations of motion are the gradients of (the tests differentiate them
  /// by nested duals as the reference for the reverse sweep).
  template <class S>
  void energy_t(const S* q, const S* v, S& T, S& Vg) const;
  template <class S>
  S elastic_t(const S* q) const;
  template <class S>
  S dissipation_t(const S* q, const S* v) const;

 private:
  struct Flex {  // modal invariants of a flexible link (empty for rigid links)
    std::shared_ptr<BeamFE> fe;
    Mat Phi;  // nodal shapes
    double m = 0, c1 = 0, J0 = 0;
    Vec a, b;                   // ∫ρφ, ∫ρxφ
    Mat M, K, D;                // ∫ρφφᵀ, ∫EIφ''φ''ᵀ, modal damping
    Eigen::RowVectorXd wL, sL;  // tip deflection and slope rows
    Vec omega;
  };
  template <class S>
  struct Frame {  // kinematics at a point of the chain
    S px, py, vx, vy, phi, om;
  };
  template <class S>
  struct FrameBar {  // adjoints of a frame's py, vx, vy, φ, ω (px enters no energy)
    S py, vx, vy, phi, om;
  };
  template <class S>
  struct ModalSums {         // of a flexible link's modes (zero for a rigid link)
    S w, wd, slope, sloped;  // tip deflection, slope and their rates
    S wa, wad, bd;           // aᵀη, aᵀη̇, bᵀη̇ (first moments of the deflection)
  };
  template <class S>
  ModalSums<S> modal_sums(int i, const S* q, const S* v) const;
  /// Walks the chain; returns the tip frame (its velocities only with T), and optionally the
  /// energies.
  template <class S>
  Frame<S> walk(const S* q, const S* v, S* T, S* Vg) const;
  /// ∂L/∂q and ∂L/∂v of L = T − V_g into gq, gv (overwritten; the rotors' terms included): the
  /// adjoint of walk().
  template <class S>
  void lagrangian_gradient(const S* q, const S* v, S* gq, S* gv) const;
  /// Link i onwards of lagrangian_gradient, from the frame f at its joint; returns its adjoint.
  template <class S>
  FrameBar<S> sweep(int i, const Frame<S>& f, const S* q, const S* v, S* gq, S* gv) const;
  /// The rest of the residual: joint springs, dampers and rotor friction, modal stiffness and
  /// damping, and −B u, added to r.
  template <class S>
  void add_forces(const S* q, const S* v, const S* u, S* r) const;

  SerialArmParams p_;
  std::vector<int> idx_theta_, idx_motor_, idx_eta_;
  std::vector<Flex> flex_;
  enum class Kind {
    joint_angle,
    joint_velocity,
    motor_angle,
    motor_velocity,
    spring_torque,
    tip_x,
    tip_y,
    tip_angle,
    modal_row
  };
  std::vector<Kind> kinds_;                      // per sensor (no string compares per call)
  std::vector<Eigen::RowVectorXd> sensor_rows_;  // strain / deflection sensors: y = row · η
  Mat B_;
};

}  // namespace flexinv
