// Planar multibody system: rigid bodies and flexible beams joined by revolute, prismatic and
// fixed joints in a tree, closed by loop joints (kinematic loops, e.g. seed 000's lambda robot).
//
// Full coordinates q_f: one per revolute / prismatic joint (angle [rad] / slide [m], in the
// order of `joints:`), then each beam's modal coordinates η [m] (in the order of `bodies:`).
// Each loop joint (revolute) ties a point of one body to a point of another:
//
//     c(q_f) = P_a(q_f) − P_b(q_f) = 0      (2 equations per loop; C = ∂c/∂q_f)
//
// and the equations of motion are   M(q_f) a_f − f(q_f, v_f) − B u + Cᵀλ = 0,  c(q_f) = 0.
//
// The solvers see the state-space form (index reduction by coordinate partitioning, as seed
// 000's projection that removes Cᵀλ): q_f = (z, q_d), with the m dependent coordinates q_d
// chosen at load among the passive joints (the best-conditioned columns of C at the initial
// configuration) and z — the drives, the other joints and every η — the model's coordinates.
// For every evaluation q_d(z) solves c = 0 by Newton's method (to rounding; from the assembled
// initial configuration, with continuation in z if Newton fails or lands on another assembly
// mode, i.e. det C_d changes sign), v_d = −C_d⁻¹ C_z ż, a_d = −C_d⁻¹ (C_z z̈ + Ċ v_f), and the
// residual is the full one with λ = −C_d⁻ᵀ r_d, i.e. Rᵀ r_f with R = ∂q_f/∂z. On AD scalars the
// Newton step is repeated with C_d at the solution once per derivative order, so duals and
// Taylor jets of q_d are exact: every method (dae's Taylor jets included) works unchanged, and
// c, C v, C a + Ċ v vanish to rounding along every trajectory and simulation.
//
// Bodies (body frame: origin at the joint to the parent, x along the body):
//   * rigid: mass m, centre of mass c (body frame), inertia I_c about it;
//   * beam: Euler–Bernoulli beam along x in its floating frame (problems/beam_fe.hpp), w(x) =
//     Σ φ_k(x) η_k, terms of second order in w dropped from T (linear beam theory, as the serial
//     arm). Its basis: the first modes of the beam on its own joint (pinned for a revolute, else
//     clamped) with the rigid bodies fixed to it as masses and a transverse support at each loop
//     point on it — for the lambda robot exactly the long link's boundary conditions in seed 000
//     (two translations locked at the first joint, one at the second), so that the model with the
//     drives held reproduces those FE frequencies.
// Joints: revolute (child angle = parent's + angle + θ), prismatic (child frame along the slide
// axis at `angle` to the parent's, origin moved by s), fixed. A revolute or prismatic joint is
// active (input = its torque [N m] / force [N]) or passive; optional viscous damping.
// Body-level Newton–Euler residuals transformed by one reverse sweep of the tree (O(n)).
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "problems/beam_fe.hpp"
#include "problems/model.hpp"

namespace flexinv {

/// A point of a body: (x, y) in a rigid body's frame, or x along a beam (y unused); body −1 is
/// the ground (world frame).
struct MbPoint {
  int body = -1;
  double x = 0, y = 0;
};

struct MbBody {
  std::string name;
  bool beam = false;
  double mass = 0, cx = 0, cy = 0, inertia = 0;  ///< rigid: [kg], centre of mass [m], [kg m^2]
  BeamProperties props;                          ///< beam
  int modes = 0;
  double zeta = 0;  ///< modal damping ratio
  double h = 0;     ///< thickness [m] (strain)
};

struct MbJoint {
  enum class Type { revolute, prismatic, fixed } type = Type::revolute;
  std::string name;
  MbPoint at;  ///< on the parent body
  int child = 0;
  double angle = 0;  ///< child frame (revolute: at θ = 0; prismatic: the slide axis) [rad]
  bool active = false;
  double damping = 0;  ///< viscous [N m s/rad] or [N s/m]
  double initial = 0;
  int source = -1;  ///< its index in the file's `joints:` (the loader orders them)
};

struct MbLoop {
  std::string name;
  MbPoint a, b;
};

enum class MbSensor {
  joint_position,
  joint_velocity,
  joint_acceleration,
  point_x,
  point_y,
  point_vx,
  point_vy,
  point_ax,
  point_ay,
  angle,
  strain,
  deflection
};

struct PlanarMultibodyParams {
  std::string name = "planar_multibody";
  double gravity = 0;  ///< [m/s^2] along −y
  std::vector<MbBody> bodies;
  std::vector<MbJoint> joints;  ///< parents before children (the loader orders them)
  std::vector<MbLoop> loops;
  std::vector<std::string> inputs;  ///< one per active joint, in joint order
  /// kind: joint_position|joint_velocity|joint_acceleration (index = joint), point_x|point_y|
  /// point_vx|point_vy|point_ax|point_ay|angle (index = entry of sensor_points), strain|deflection
  /// (index = body, x).
  std::vector<Sensor> sensors;
  std::vector<MbPoint> sensor_points;  ///< per sensor (unused for joint and beam sensors)
  /// Per sensor: point sensors measured with every beam deflection scaled by this factor
  /// (1: the real point; 0: the rigid mechanism's; between: seed 001's λ-output, which a
  /// non-collocated end-effector is often invertible through when the point itself is not).
  std::vector<double> deflection_scale;
};

class PlanarMultibody : public ModelT<PlanarMultibody> {
 public:
  /// Builds the model: mode shapes, partition, assembly of the initial configuration. Throws
  /// InputError naming a loop that cannot close or constraints that are redundant.
  explicit PlanarMultibody(PlanarMultibodyParams p);
  const PlanarMultibodyParams& params() const { return p_; }

  int full_count() const { return nf_; }
  int constraint_count() const override { return 2 * static_cast<int>(p_.loops.size()); }
  std::array<double, 2> constraint_violation(const Vec& z, const Vec& zd) const override;
  /// Bodies' masses and inertias, beams' E, rho, zeta, joints' damping (problems/
  /// multibody_parameters.cpp), named bodies[NAME].mass, joints[NAME].damping, …
  /// Only the sensors `keep` (the deflection-scaled ones close the loops once more per scale).
  std::shared_ptr<const Model> with_sensors(const std::vector<int>& keep) const override;
  std::vector<ModelParameter> parameters() const override;
  std::shared_ptr<Model> with_parameters(
      const std::vector<std::pair<std::string, double>>& values) const override;
  const std::vector<std::string>& full_coordinates() const { return full_names_; }
  /// Index in q_f of each model coordinate (z), and of each dependent coordinate.
  const std::vector<int>& independent() const { return indep_; }
  const std::vector<int>& dependent() const { return dep_; }
  /// Index in q_f of joint j's coordinate (−1 for a fixed joint); first η of body b (−1: rigid).
  int joint_coordinate(int j) const { return jq_[j]; }
  int eta_index(int b) const { return eta_[b]; }
  /// Natural frequencies [rad/s] of beam b's basis problem (empty for rigid bodies).
  const Vec& beam_omega(int b) const { return beams_[b].omega; }

  /// Full coordinates, velocities, accelerations for the model's (z, ż, z̈).
  void full_state(const Vec& z, const Vec& zd, const Vec& zdd, Vec& q, Vec& v, Vec& a) const;
  /// c(q_f), C(q_f) (m × n_f) and Ċ v_f, by the model's own kinematics.
  Vec constraints(const Vec& q) const;
  Mat constraint_jacobian(const Vec& q) const;
  /// c̈ = C a_f + Ċ v_f: the loop points' relative acceleration at a full state.
  Vec constraint_acceleration(const Vec& q, const Vec& v, const Vec& a) const;
  /// Loop forces λ [N] (2 per loop: the force on body a at its point, world frame) for a state
  /// of the model and inputs: r_f + Cᵀλ has zero dependent rows.
  Vec multipliers(double t, const Vec& z, const Vec& zd, const Vec& zdd, const Vec& u) const;
  /// Residual of the full (unreduced) equations M a_f − f − B u (n_f; without Cᵀλ).
  Vec full_residual(double t, const Vec& q, const Vec& v, const Vec& a, const Vec& u) const;

  template <class S>
  void residual_t(double t, const S* q, const S* v, const S* a, const S* u, S* r) const;
  template <class S>
  void outputs_t(const S* q, const S* v, const S* a, S* y) const;

  /// Rᵀ M_f R from the full model's residual at unit accelerations (double precision, no AD).
  Mat mass_matrix(const Vec& z) const override;
  double kinetic_energy(const Vec& q, const Vec& v) const override;
  double potential_energy(const Vec& q) const override;
  double elastic_energy(const Vec& q) const override;
  Mat rigid_embedding() const override;

  template <class S>
  struct Frame {  // a body frame, or a point frame: position, angle, their rates
    S px, py, c, s, phi, vx, vy, om, ax, ay, al;
  };

 private:
  struct Beam {  // modal invariants of a beam body
    std::shared_ptr<BeamFE> fe;
    Mat Phi;
    double m = 0, c1 = 0, J0 = 0;
    Vec a, b, omega;
    Mat M, K, D;
  };
  struct Geom {  // a point: body, local position, and for beams the rows w(x), w'(x), w''(x)
    int body = -1;
    double x = 0, y = 0;
    Eigen::RowVectorXd w, s, k;
  };
  Geom geom(const MbPoint& p) const;
  void build_beams();
  void choose_partition();
  void assemble_initial();

  template <class S>
  Frame<S> point(const Geom& g, const Frame<S>& F, const S* q, const S* v, const S* a,
                 int level) const;
  /// Body frames from full q, v, a (level 0: positions; 1: + velocities; 2: + accelerations).
  template <class S>
  void forward(const S* q, const S* v, const S* a, int level, Frame<S>* body) const;
  /// Generalized forces of body-coordinate forces acc (3 per body: Fx, Fy, Fφ; overwritten),
  /// added to r (n_f).
  template <class S>
  void reverse(const S* q, const Frame<S>* body, S* acc, S* r) const;
  /// Adds a force F (world) and moment Mφ at point g to acc / r (its η rows).
  template <class S>
  void add_point_force(const Geom& g, const Frame<S>* body, const S* q, const S& Fx, const S& Fy,
                       const S& Mphi, S* acc, S* r) const;
  /// Point g of its body (or of the ground, at rest).
  template <class S>
  Frame<S> point_at(const Geom& g, const Frame<S>* body, const S* q, const S* v, const S* a,
                    int level) const;
  /// The loops' P_a − P_b: positions (level 0, c) or accelerations (level 2, c̈).
  template <class S>
  void loop_difference(const S* q, const S* v, const S* a, int level, const Frame<S>* body,
                       S* c) const;
  /// Rows of C (m × n_f, row-major) at q.
  template <class S>
  void jacobian_rows(const S* q, const Frame<S>* body, S* C) const;
  /// The dependent coordinates of q (the z entries set), q_d from c = 0.
  template <class S>
  void close_loops(S* q) const;
  /// q_d in double precision; W (if given) receives C_d⁻¹ there (m × m, row-major).
  void close_loops_double(double* q, double* W = nullptr) const;
  /// Full q, v, a (and body frames at level 2, and C rows) from z, ż, z̈.
  template <class S>
  void full_from_reduced(const S* z, const S* zd, const S* zdd, S* q, S* v, S* a, Frame<S>* body,
                         S* C, int level = 2) const;
  /// M a − f − B u on full coordinates, body frames at level 2 given.
  template <class S>
  void full_residual_t(const S* q, const S* v, const S* a, const S* u, const Frame<S>* body,
                       S* r) const;

  PlanarMultibodyParams p_;
  int nf_ = 0, m_ = 0;
  std::vector<std::string> full_names_;
  std::vector<int> jq_, eta_, indep_, dep_, input_joint_, z_of_full_;
  std::vector<int> parent_joint_;  // per body: the joint whose child it is
  std::vector<Beam> beams_;
  std::vector<Geom> joint_at_;                // per joint: its point on the parent
  std::vector<std::array<Geom, 2>> loop_at_;  // per loop
  std::vector<Geom> sensor_at_;               // per sensor
  std::vector<MbSensor> kinds_;               // per sensor
  int output_level_ = 0;                      // kinematics the sensors need (0, 1, 2)
  std::vector<bool> z_is_eta_;                // per model coordinate: a modal coordinate
  Vec qf0_;                                   // assembled initial full configuration
  double det_sign0_ = 1;                      // sign of det C_d there (the assembly mode)
  std::uint64_t id_ = 0;                      // unique per instance (the closure memo's key)
};

}  // namespace flexinv
