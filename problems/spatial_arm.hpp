// Spatial serial arm: rigid bodies joined by revolute or prismatic joints with arbitrary axes and
// origins (a URDF's kinematic chain, problems/urdf_io.cpp), full inertia tensors, gravity; each
// joint rigid or elastic (Spong).
//
// Bodies 0..n: body 0 is the base (fixed to the world), joint i moves body i + 1 relative to body
// i. The frame of body i + 1 is that of body i times the joint's constant origin (R_i, p_i) times
// the joint motion (a rotation by θ about the unit axis a_i, or a translation θ a_i). Everything
// rigidly attached to a body (fixed and locked joints, branches off the chain, a payload) is
// merged into its mass, centre of mass and inertia by the loader.
//
// State layout, joint by joint: θ_i (link side [rad] or [m]), then θ_m,i (motor angle, elastic
// joints only). v = q̇. Inputs: one motor torque (or force) per joint, motor side.
//
// Equations of motion by the recursive Newton–Euler algorithm in world coordinates (gravity as an
// upward acceleration of the base, g along +z): a forward sweep of ω, ω̇ and the origins'
// accelerations, a backward sweep of the forces and moments each joint transmits; the joint
// torque τ_i = a_iᵀ n_i (prismatic: a_iᵀ f_i) is the link side of
//     rigid joint:    r_θ = τ + J_m N² θ̈ + B_m N² θ̇ − N u
//     elastic joint:  r_θ = τ − k δ − d δ̇,   r_m = J_m θ̈_m + B_m θ̇_m + (k δ + d δ̇)/N − u,
//                     δ = θ_m/N − θ
// (Spong: the rotor's kinetic energy is ½ J_m θ̇_m² alone; its mass belongs to the links), the
// same conventions as the planar serial arm (problems/serial_arm.hpp), which the planar special
// case reproduces. Templated over the project's AD scalars like every model.
#pragma once

#include <Eigen/Dense>
#include <array>
#include <string>
#include <vector>

#include "problems/model.hpp"

namespace flexinv {

struct SpatialBody {
  std::string name;  ///< the URDF link that defines its frame
  double mass = 0;
  Eigen::Vector3d com = Eigen::Vector3d::Zero();      ///< in the body frame [m]
  Eigen::Matrix3d inertia = Eigen::Matrix3d::Zero();  ///< about the com, body axes [kg m^2]
  std::vector<std::string> merged;                    ///< links merged into it
};

struct SpatialJoint {
  std::string name;
  enum class Type { revolute, prismatic } type = Type::revolute;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();  ///< joint frame in the parent body's
  Eigen::Vector3d p = Eigen::Vector3d::Zero();      ///< joint origin in the parent body [m]
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();  ///< unit, joint frame
  bool elastic = false;
  double stiffness = 0;                        ///< [N m/rad] or [N/m]
  double damping = 0;                          ///< spring damper
  double motor_inertia = 0;                    ///< rotor [kg m^2]
  double motor_viscous = 0;                    ///< rotor viscous friction
  double gear_ratio = 1;                       ///< motor angle / link angle
  double initial = 0;                          ///< link side, at the start
  double lower = -INFINITY, upper = INFINITY;  ///< the URDF's limits (documentation, checks)
};

enum class SpatialSensor {
  joint_angle,
  joint_velocity,
  motor_angle,
  motor_velocity,
  spring_torque,
  point_x,
  point_y,
  point_z,
  point_vx,
  point_vy,
  point_vz,
  point_ax,
  point_ay,
  point_az,
  rotation  ///< entry (row, col) of the link frame's orientation in the world (axes as columns)
};

struct SpatialArmParams {
  std::string name = "spatial_arm";
  double gravity = 0;               ///< [m/s^2] along −z of the base
  std::vector<SpatialBody> bodies;  ///< n + 1: the base, then one per joint
  std::vector<SpatialJoint> joints;
  std::vector<std::string> inputs;  ///< one per joint
  /// Sensor::index: the joint (joint sensors) or the body (point sensors).
  std::vector<Sensor> sensors;
  std::vector<SpatialSensor> kinds;     ///< per sensor
  std::vector<Eigen::Vector3d> points;  ///< per sensor: the point in its body's frame
  /// Per sensor (rotation): the sensor frame's axes in its body's frame, and the entry (row, col).
  std::vector<Eigen::Matrix3d> frames;
  std::vector<std::array<int, 2>> entries;
  std::string description;  ///< where it came from (the URDF, locked joints)
};

class SpatialArm : public ModelT<SpatialArm> {
 public:
  explicit SpatialArm(SpatialArmParams p);
  const SpatialArmParams& params() const { return p_; }
  int joints() const { return static_cast<int>(p_.joints.size()); }
  int theta_index(int i) const { return idx_theta_[i]; }
  int motor_index(int i) const { return idx_motor_[i]; }  ///< −1 for rigid joints

  template <class S>
  void residual_t(double t, const S* q, const S* v, const S* a, const S* u, S* r) const;
  template <class S>
  void outputs_t(const S* q, const S* v, const S* a, S* y) const;

  /// M(q) by the composite-rigid-body algorithm on the positions, not by AD.
  Mat mass_matrix(const Vec& q) const override;
  double kinetic_energy(const Vec& q, const Vec& v) const override;
  double potential_energy(const Vec& q) const override;
  double elastic_energy(const Vec& q) const override;
  Mat rigid_embedding() const override;
  std::optional<Spring> spring(int input) const override;
  /// Every joint's spring, damper and rotor (what the URDF does not hold, and diagnose fits),
  /// named joints[NAME].stiffness …, found in the file at joints.NAME.stiffness.
  /// Only the sensors `keep`: the kinematics then run to the level those need (the hand's
  /// position alone needs no velocities).
  std::shared_ptr<const Model> with_sensors(const std::vector<int>& keep) const override;
  std::vector<ModelParameter> parameters() const override;
  std::shared_ptr<Model> with_parameters(
      const std::vector<std::pair<std::string, double>>& values) const override;

  /// World position of a point of body b (its frame's coordinates) at the link angles q.
  Eigen::Vector3d point(const Vec& q, int body, const Eigen::Vector3d& at) const;
  /// Total mass and centre of mass (world) at q.
  double total_mass() const;
  Eigen::Vector3d center_of_mass(const Vec& q) const;

 private:
  template <class S>
  struct Kin;  // world kinematics of every body (stack slots for the most bodies supported)
  template <class S>
  void kinematics(const S* q, const S* v, const S* a, int level, Kin<S>& k) const;
  SpatialArmParams p_;
  std::vector<int> idx_theta_, idx_motor_;
};

}  // namespace flexinv
