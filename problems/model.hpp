// The interface every robot model provides to the solvers.
//
// Generalized coordinates q (joint angles, motor angles, elastic modal coordinates), velocities
// v = q̇, inputs u. The equations of motion are given as the generalized-force residual
//
//     r(t, q, v, a, u) = M(q) a − f(q, v, t) − B(q) u = 0,        a = v̇,
//
// i.e. inverse dynamics. Forward simulation solves r = 0 for a, inversion solves it for u, and its
// Jacobians ∂r/∂q, ∂r/∂v, ∂r/∂a = M, ∂r/∂u = −B come from forward-mode automatic differentiation of
// the same templated code (problems/dual.hpp). Sensors are y(q, v, a).
//
// A model is immutable after construction and safe to share between threads; solvers keep their
// own workspaces.
#pragma once

#include <Eigen/Dense>
#include <array>
#include <initializer_list>
#include <memory>
#include <new>
#include <optional>
#include <string>
#include <type_traits>
#include <vector>

#include "problems/dual.hpp"
#include "problems/jet.hpp"

namespace flexinv {

struct EffectSpec;  // problems/effects.hpp

/// Upper bound on generalized coordinates: model terms use fixed-size stack buffers, so that
/// evaluating a model never allocates (real-time loops call them).
constexpr int kMaxCoordinates = 64;

/// Stack storage for up to N scalars of which only the first `used` are default-initialised
/// (the rest never touched): for per-body or per-loop arrays sized for the largest model.
template <class T, int N>
class ScratchArray {
 public:
  static_assert(std::is_trivially_destructible_v<T>, "scratch scalars are never destroyed");
  explicit ScratchArray(int used) {
    for (int i = 0; i < used; ++i) new (data() + i) T();
  }
  ScratchArray(const ScratchArray&) = delete;
  ScratchArray& operator=(const ScratchArray&) = delete;
  T* data() { return reinterpret_cast<T*>(raw_); }
  const T* data() const { return reinterpret_cast<const T*>(raw_); }
  T& operator[](int i) { return data()[i]; }
  const T& operator[](int i) const { return data()[i]; }

 private:
  alignas(T) unsigned char raw_[sizeof(T) * N];
};

/// Calls f(S* buffer) with `count` default-initialised scalars on the stack, in the smallest of a
/// few fixed sizes that fits (on the heap beyond 4 kMaxCoordinates). Only those `count` are
/// initialised (ScratchArray): zeroing whole arrays (64 jets for a 4-coordinate arm's 18) cost
/// more than the arithmetic on them.
template <class S, class F>
void with_scratch(int count, F&& f) {
  auto on_stack = [&]<int Cap>() {
    ScratchArray<S, Cap> b(count);
    f(b.data());
  };
  if (count <= 16) {
    on_stack.template operator()<16>();
  } else if (count <= 64) {
    on_stack.template operator()<64>();
  } else if (count <= 4 * kMaxCoordinates) {
    on_stack.template operator()<4 * kMaxCoordinates>();
  } else {
    std::vector<S> b(static_cast<size_t>(count));
    f(b.data());
  }
}

using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;

// Taylor jets in time (problems/jet.hpp) and their directional derivatives: the servo-constraint
// inversion (solvers/inversion/servo_constraints.hpp) evaluates the model on them to get the output
// derivatives y, ẏ, …, y^(r) along the motion and their exact Jacobians. Degrees 2 and 3 (equations
// of motion along the motion, orders 1 and 2; their Jacobians on degree 2) with degree 4 (sensors)
// serve relative degrees up to 4 (rigid and flexible-joint arms; sensors on degree 3 where 3
// suffices: damped elastic joints, on degree 2 where 2 does: position outputs of relative degree
// 2, rigid arms and the lambda robot), degree 8 up to 8 (spring chains).
using Taylor2 = Jet<2>;
using Taylor3 = Jet<3>;
using Taylor4 = Jet<4>;
using Taylor8 = Jet<8>;
using DTaylor2 = Dual<Taylor2>;
using DTaylor4 = Dual<Taylor4>;
using DTaylor8 = Dual<Taylor8>;

// Every scalar the residual and the sensors are instantiated for, and the jets of the residual
// along a motion (Model::residual_along).
#define FLEXINV_RESIDUAL_SCALARS(X) \
  X(double) X(Dual1) X(Taylor2) X(Taylor3) X(Taylor8) X(DTaylor2) X(DTaylor8)
#define FLEXINV_OUTPUT_SCALARS(X)                                                       \
  X(double)                                                                             \
  X(Dual1) X(Dual2) X(Taylor2) X(Taylor3) X(Taylor4) X(Taylor8) X(DTaylor2) X(DTaylor4) \
      X(DTaylor8)
#define FLEXINV_ALONG_SCALARS(X) X(Taylor2) X(Taylor3) X(Taylor8)

/// Whether a sensor depends on positions only, or also on velocities / accelerations.
enum class Level { position = 0, velocity = 1, acceleration = 2 };

struct Sensor {
  std::string name;
  std::string kind;
  std::string unit;
  Level level = Level::position;
  int index = -1;  ///< joint / link / mass the sensor belongs to (0-based), -1 if none
  double x = 0;    ///< position along a link [m] (strain gauges)
};

/// A physical parameter of a model: what the diagnosis fits and Model::with_parameters sets.
struct ModelParameter {
  std::string name;  ///< "E", "joints[1].stiffness": also where the model file holds it
  std::string path;  ///< that place as a path of the model file: "parameters.E"
  std::string unit;
  double value = 0;
  double min = 0, max = 0;  ///< valid range (min excluded when min_open: a value must be > min)
  bool min_open = true;
  enum class Kind { stiffness, damping, inertia, mass, geometry } kind = Kind::geometry;
  /// Where the diagnosis searches it; empty (search_min == search_max) if it does not. Ranges
  /// come from physics (a damping ratio from 0; stiffness and inertia over a wide log range),
  /// not from a small factor around the nominal value.
  double search_min = 0, search_max = 0;
  bool searched() const { return search_max > search_min; }
  /// What real structures have (empty if unknown): a fit outside is flagged, with why.
  double plausible_min = 0, plausible_max = 0;
  std::string plausible_why;
  int actuator_input = -1;  ///< an inertia on the actuator side of this input (a hub), or −1
};

/// A linear spring of the model between an actuator and what it drives (an elastic joint's
/// spring, a flexible link's beam): generalized force K q on the coordinates `coords`, and the
/// deflection s = amplitude · q[coords] that measures it.
struct Spring {
  std::string what;  ///< "the beam", "the spring of joint 2"
  std::vector<int> coords;
  Mat K;                         ///< |coords| × |coords|
  Eigen::RowVectorXd amplitude;  ///< |coords|
  bool beam = false;             ///< a beam (distributed) rather than a joint spring
};

/// A parameter named and found at `path` in the model file: > 0 if `positive` (else >= 0), no
/// upper bound; if `searched` and value > 0 the diagnosis searches it over 0.1..10 of its value.
ModelParameter physical_parameter(const std::string& path, const std::string& unit, double value,
                                  bool positive, ModelParameter::Kind kind, bool searched);
/// A flexible beam's Young's modulus E, mass per length rho and modal damping ratio zeta, named
/// `name_prefix` + "E" … and found at `path_prefix` + "E" …: E and rho searched over 0.1..10 of
/// their values, zeta from 0 to 0.5 whatever its nominal value; plausible ranges of real links.
std::vector<ModelParameter> beam_parameters(const std::string& name_prefix,
                                            const std::string& path_prefix, double E, double rho,
                                            double zeta);

class Model;
/// The parameter `name` of `list` if `value` is within its range; else InputError naming the
/// model, the parameter, the value and the range.
const ModelParameter& checked_parameter(const Model& model, const std::vector<ModelParameter>& list,
                                        const std::string& name, double value);

class Model {
 public:
  virtual ~Model() = default;

  const std::string& name() const { return name_; }
  const std::string& type() const { return type_; }
  int nq() const { return static_cast<int>(coordinates_.size()); }
  int nu() const { return static_cast<int>(inputs_.size()); }
  int ny() const { return static_cast<int>(sensors_.size()); }
  const std::vector<std::string>& coordinates() const { return coordinates_; }
  const std::vector<std::string>& coordinate_units() const { return coordinate_units_; }
  const std::vector<std::string>& inputs() const { return inputs_; }
  const std::vector<std::string>& input_units() const { return input_units_; }
  const std::vector<Sensor>& sensors() const { return sensors_; }
  /// Index of a sensor by name, -1 if absent.
  int sensor_index(const std::string& name) const;
  /// Index of an input by name, -1 if absent.
  int input_index(const std::string& name) const;

  /// Configuration and velocity the model starts from unless told otherwise.
  const Vec& initial_q() const { return q0_; }
  const Vec& initial_v() const { return v0_; }

  /// The `effects:` of the model file (problems/effects.hpp), including the input-signal ones
  /// (delay, saturation) that solvers apply around the model. Empty for a bare model.
  const std::vector<EffectSpec>& effect_list() const;
  /// Set once by the loader, before the model is shared.
  void attach_effects(std::vector<EffectSpec> effects);

  // --- equations of motion, and sensors (one overload per scalar in the lists above) ---------
#define FLEXINV_DECLARE_RESIDUAL(S) \
  virtual void residual(double t, const S* q, const S* v, const S* a, const S* u, S* r) const = 0;
#define FLEXINV_DECLARE_OUTPUTS(S) \
  virtual void outputs(const S* q, const S* v, const S* a, S* y) const = 0;
  /// The residual along one motion in time: q, v, a are the Taylor jets of q(τ), q̇(τ), q̈(τ)
  /// (v_k = (k+1) q_{k+1}, a_k = (k+1) v_{k+1}). Returns coefficients 0..K−1 of r(τ); coefficient
  /// K is unspecified. A model whose equations hold a time derivative (d/dt ∂T/∂v) takes it from
  /// the jet itself instead of a time-dual (about half the work); by default, residual().
#define FLEXINV_DECLARE_ALONG(S)                                                              \
  virtual void residual_along(double t, const S* q, const S* v, const S* a, const S* u, S* r) \
      const = 0;
  FLEXINV_RESIDUAL_SCALARS(FLEXINV_DECLARE_RESIDUAL)
  FLEXINV_OUTPUT_SCALARS(FLEXINV_DECLARE_OUTPUTS)
  FLEXINV_ALONG_SCALARS(FLEXINV_DECLARE_ALONG)
#undef FLEXINV_DECLARE_RESIDUAL
#undef FLEXINV_DECLARE_OUTPUTS
#undef FLEXINV_DECLARE_ALONG
  // --- energy ----------------------------------------------------------------------------------
  virtual double kinetic_energy(const Vec& q, const Vec& v) const = 0;
  /// Potential energy: elastic (springs, beam bending) plus gravity.
  virtual double potential_energy(const Vec& q) const = 0;
  /// Elastic part of the potential energy only (what `optimal` minimises and `compare` reports).
  virtual double elastic_energy(const Vec& q) const = 0;

  // --- physical parameters and structure ----------------------------------------------------
  /// The model's physical parameters (empty if it exposes none).
  virtual std::vector<ModelParameter> parameters() const { return {}; }
  /// The same model with some parameters changed (by name); its effects are kept. Throws
  /// InputError naming the parameter for an unknown name or a value outside its range.
  virtual std::shared_ptr<Model> with_parameters(
      const std::vector<std::pair<std::string, double>>& values) const;
  /// The spring input k drives, if any (a rigid joint, a model without springs: none).
  virtual std::optional<Spring> spring(int input) const;
  /// The same model with only the sensors `keep` (indices, in that order), where a model whose
  /// sensors are costly to evaluate together can build one; else null. The servo constraints
  /// use it: they evaluate every sensor on dual Taylor jets but need only the outputs.
  virtual std::shared_ptr<const Model> with_sensors(const std::vector<int>&) const {
    return nullptr;
  }
  /// Whether residual_along is the model's own (cheaper on time jets than residual(); else the
  /// same function, and a first-order coefficient is better had from a Dual1 evaluation).
  virtual bool has_own_residual_along() const = 0;

  // --- kinematic loops (problems/multibody.hpp): none by default ------------------------------
  /// Holonomic constraints c(q_f) = 0 of the model's full description (2 per loop joint). A
  /// model with loops is in state-space form: its coordinates q are the independent ones and
  /// the dependent ones follow from c = 0, so the solvers need not know about the loops.
  virtual int constraint_count() const { return 0; }
  /// max |c(q_f)| and max |C(q_f) v_f| at the state (q, v), by the model's own kinematics:
  /// what every trajectory and simulation reports (zero to rounding unless the closure failed).
  virtual std::array<double, 2> constraint_violation(const Vec& q, const Vec& v) const;

  /// Rigid-body embedding: with every elastic coordinate frozen (beam modes zero, joint springs
  /// undeflected) the configuration is q = T q_r; T is nq × nr. Rigid inversion needs nr == nu.
  virtual Mat rigid_embedding() const = 0;

  // --- conveniences built on the virtual interface (model.cpp); sizes checked -----------------
  Vec residual(double t, const Vec& q, const Vec& v, const Vec& a, const Vec& u) const;
  Vec outputs(const Vec& q, const Vec& v, const Vec& a) const;
  /// Jacobians of the residual; any pointer may be null.
  void residual_jacobians(double t, const Vec& q, const Vec& v, const Vec& a, const Vec& u, Mat* dq,
                          Mat* dv, Mat* da, Mat* du) const;
  /// M(q) = ∂r/∂a. Default: automatic differentiation of the residual; models with a cheaper
  /// route (the Hessian of the kinetic energy) override it.
  virtual Mat mass_matrix(const Vec& q) const;
  /// True if the residual is affine in (q, v, a, u) (solvers may then linearise once).
  virtual bool is_linear() const { return false; }
  /// Accelerations for given state and input: solves M(q) a = −r(t, q, v, 0, u).
  Vec accelerations(double t, const Vec& q, const Vec& v, const Vec& u) const;
  /// Jacobians of the sensors with respect to q, v, a (ny × nq each); pointers may be null.
  void output_jacobians(const Vec& q, const Vec& v, const Vec& a, Mat* dq, Mat* dv, Mat* da) const;

 protected:
  /// Throws std::invalid_argument naming the function, the argument, its size and the expected.
  void check_sizes(const char* where, std::initializer_list<std::pair<const Vec*, int>> args,
                   const char* names) const;
  std::string name_, type_;
  std::vector<std::string> coordinates_, coordinate_units_, inputs_, input_units_;
  std::vector<Sensor> sensors_;
  Vec q0_, v0_;
  std::shared_ptr<const std::vector<EffectSpec>> effects_;
};

/// Bridges a model's templated terms to the virtual interface (one instantiation per scalar).
/// Derived implements
///   template <class S> void residual_t(double t, const S* q, const S* v, const S* a,
///                                      const S* u, S* r) const;
///   template <class S> void outputs_t(const S* q, const S* v, const S* a, S* y) const;
/// and optionally
///   template <class J> void residual_along_t(double t, const J* q, const J* v, const J* a,
///                                            const J* u, J* r) const;
/// (instantiated for FLEXINV_ALONG_SCALARS: #define FLEXINV_MODEL_HAS_ALONG before including
/// model_instantiate.inc); without it, residual_along is residual_t.
template <class Derived>
class ModelT : public Model {
 public:
#define FLEXINV_OVERRIDE_RESIDUAL(S)                                                             \
  void residual(double t, const S* q, const S* v, const S* a, const S* u, S* r) const override { \
    self().residual_t(t, q, v, a, u, r);                                                         \
  }
#define FLEXINV_OVERRIDE_OUTPUTS(S)                                       \
  void outputs(const S* q, const S* v, const S* a, S* y) const override { \
    self().outputs_t(q, v, a, y);                                         \
  }
#define FLEXINV_OVERRIDE_ALONG(S)                                                     \
  void residual_along(double t, const S* q, const S* v, const S* a, const S* u, S* r) \
      const override {                                                                \
    if constexpr (requires { self().residual_along_t(t, q, v, a, u, r); })            \
      self().residual_along_t(t, q, v, a, u, r);                                      \
    else                                                                              \
      self().residual_t(t, q, v, a, u, r);                                            \
  }
  FLEXINV_RESIDUAL_SCALARS(FLEXINV_OVERRIDE_RESIDUAL)
  FLEXINV_OUTPUT_SCALARS(FLEXINV_OVERRIDE_OUTPUTS)
  FLEXINV_ALONG_SCALARS(FLEXINV_OVERRIDE_ALONG)
#undef FLEXINV_OVERRIDE_RESIDUAL
#undef FLEXINV_OVERRIDE_OUTPUTS
#undef FLEXINV_OVERRIDE_ALONG
  bool has_own_residual_along() const override {
    const Taylor2* j = nullptr;
    Taylor2* r = nullptr;
    return requires { self().residual_along_t(0.0, j, j, j, j, r); };
  }
  using Model::outputs;
  using Model::residual;

 private:
  const Derived& self() const { return static_cast<const Derived&>(*this); }
};

/// A model's .cpp instantiates its templated terms for every scalar with
///   #define FLEXINV_MODEL_CLASS Name
///   #include "problems/model_instantiate.inc"

/// The model with every elastic coordinate frozen: q = T q_r. Its residual is the projection
/// Tᵀ r(t, T q_r, T v_r, T a_r, u) (virtual power with the elastic coordinates locked), so it is
/// itself a model and can be simulated (rigid replay) or inverted.
class RigidModel : public ModelT<RigidModel> {
 public:
  explicit RigidModel(std::shared_ptr<const Model> flexible);
  const Model& flexible() const { return *flex_; }
  const Mat& embedding() const { return T_; }
  Vec embed(const Vec& q_r) const { return T_ * q_r; }

  template <class S>
  void residual_t(double t, const S* q, const S* v, const S* a, const S* u, S* r) const;
  template <class S>
  void outputs_t(const S* q, const S* v, const S* a, S* y) const;

  double kinetic_energy(const Vec& q, const Vec& v) const override;
  double potential_energy(const Vec& q) const override;
  double elastic_energy(const Vec& q) const override;
  Mat rigid_embedding() const override;

 private:
  std::shared_ptr<const Model> flex_;
  Mat T_;
};

}  // namespace flexinv
