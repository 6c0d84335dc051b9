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
#include <memory>
#include <string>
#include <vector>

#include "problems/dual.hpp"

namespace flexinv {

/// Upper bound on generalized coordinates: model terms use fixed-size stack buffers, so that
/// evaluating a model never allocates (real-time loops call them).
constexpr int kMaxCoordinates = 64;

using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;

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

  // --- equations of motion ---------------------------------------------------------------------
  virtual void residual(double t, const double* q, const double* v, const double* a,
                        const double* u, double* r) const = 0;
  virtual void residual(double t, const Dual1* q, const Dual1* v, const Dual1* a, const Dual1* u,
                        Dual1* r) const = 0;
  // --- sensors ---------------------------------------------------------------------------------
  virtual void outputs(const double* q, const double* v, const double* a, double* y) const = 0;
  virtual void outputs(const Dual1* q, const Dual1* v, const Dual1* a, Dual1* y) const = 0;
  virtual void outputs(const Dual2* q, const Dual2* v, const Dual2* a, Dual2* y) const = 0;
  // --- energy ----------------------------------------------------------------------------------
  virtual double kinetic_energy(const Vec& q, const Vec& v) const = 0;
  /// Potential energy: elastic (springs, beam bending) plus gravity.
  virtual double potential_energy(const Vec& q) const = 0;
  /// Elastic part of the potential energy only (what `optimal` minimises and `compare` reports).
  virtual double elastic_energy(const Vec& q) const = 0;

  /// Rigid-body embedding: with every elastic coordinate frozen (beam modes zero, joint springs
  /// undeflected) the configuration is q = T q_r; T is nq × nr. Rigid inversion needs nr == nu.
  virtual Mat rigid_embedding() const = 0;

  // --- conveniences built on the virtual interface (model.cpp) ---------------------------------
  Vec residual(double t, const Vec& q, const Vec& v, const Vec& a, const Vec& u) const;
  Vec outputs(const Vec& q, const Vec& v, const Vec& a) const;
  /// Jacobians of the residual; any pointer may be null.
  void residual_jacobians(double t, const Vec& q, const Vec& v, const Vec& a, const Vec& u,
                          Mat* dq, Mat* dv, Mat* da, Mat* du) const;
  Mat mass_matrix(const Vec& q) const;
  /// Accelerations for given state and input: solves M(q) a = −r(t, q, v, 0, u).
  Vec accelerations(double t, const Vec& q, const Vec& v, const Vec& u) const;
  /// Jacobians of the sensors with respect to q, v, a (ny × nq each); pointers may be null.
  void output_jacobians(const Vec& q, const Vec& v, const Vec& a, Mat* dq, Mat* dv,
                        Mat* da) const;

 protected:
  std::string name_, type_;
  std::vector<std::string> coordinates_, coordinate_units_, inputs_, input_units_;
  std::vector<Sensor> sensors_;
  Vec q0_, v0_;
};

/// Bridges a model's templated terms to the virtual interface (one instantiation per scalar).
/// Derived implements
///   template <class S> void residual_t(double t, const S* q, const S* v, const S* a,
///                                      const S* u, S* r) const;
///   template <class S> void outputs_t(const S* q, const S* v, const S* a, S* y) const;
template <class Derived>
class ModelT : public Model {
 public:
  void residual(double t, const double* q, const double* v, const double* a, const double* u,
                double* r) const override {
    self().residual_t(t, q, v, a, u, r);
  }
  void residual(double t, const Dual1* q, const Dual1* v, const Dual1* a, const Dual1* u,
                Dual1* r) const override {
    self().residual_t(t, q, v, a, u, r);
  }
  void outputs(const double* q, const double* v, const double* a, double* y) const override {
    self().outputs_t(q, v, a, y);
  }
  void outputs(const Dual1* q, const Dual1* v, const Dual1* a, Dual1* y) const override {
    self().outputs_t(q, v, a, y);
  }
  void outputs(const Dual2* q, const Dual2* v, const Dual2* a, Dual2* y) const override {
    self().outputs_t(q, v, a, y);
  }
  using Model::outputs;
  using Model::residual;

 private:
  const Derived& self() const { return static_cast<const Derived&>(*this); }
};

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
