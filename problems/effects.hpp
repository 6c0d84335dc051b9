// Physical effects added to a model: friction, actuator electrics, unmodelled modes, stiffness
// nonlinearity, sensor offsets (model field `effects:`), and the input-signal effects delay and
// saturation. The diagnosis (solvers/identification/diagnose.hpp) fits them to measurements; a user
// writes them into a model file by hand; every method simulates and inverts the model with them.
//
// Effects that change the equations of motion wrap the base model in an EffectModel:
//   coulomb_friction  on the coordinate an input drives (largest |B| entry):
//                     r_j += F(v_j),  F(ω) = tanh(ω/dv)·(τ_c + (τ_s − τ_c)·exp(−(ω/dv)²))
//                     a smooth Karnopp law: sliding friction τ_c, breakaway τ_s, velocity dead
//                     zone dv inside which friction ramps through zero (stiction).
//   viscous_friction  r_j += b v_j.
//   motor_electrical  the input becomes the armature voltage V; one coordinate more, the charge,
//                     whose velocity is the current i:  L di/dt + R i + k_e v_j = V, and the base
//                     model's input is the motor torque k_t i (R, L, k_t, k_e at the joint side,
//                     gear included).
//   extra_mode        one coordinate more, a spectator mode η the base model lacks (a torsion
//                     mode seen by one strain gauge, seed 004):  η̈ + 2ζωη̇ + ω²η = g_u τ, with τ
//                     the torque of its input; sensors y_s += g_s η. Only g_u·g_s is observable.
//   amplitude_dependent_stiffness  the spring the input drives (Model::spring: a flexible
//                     link's beam, an elastic joint's spring), force K q, deflection s = c q:
//                     K q → (1 + κ s²) K q  [κ in 1/m² for the beam's tip deflection w(L), 1/rad²
//                     for a joint's θ_m/G − θ]. Hardening κ > 0, softening κ < 0.
//   sensor_gain       y_s ← gain · y_s (calibration), before any offset.
//   sensor_offset     y_s += offset.
//   backlash          one more coordinate, the motor angle θ_m with inertia J_motor, on the other
//                     side of a gear gap of total width w: J_m θ̈_m = u − τ_g, and the joint gets
//                     τ_g = k·dz(θ_m − θ) + c·gate·(θ̇_m − θ̇), dz the dead zone of half-width w/2
//                     (smoothed over 2 % of it), gate its slope; the base model's inertia at the
//                     joint is then the link side only. Contact: stiffness (default
//                     J_motor·(2π·200 Hz)²) and damping (default half-critical).
// Effects on the input signal (InputEffects), applied before the model sees the input:
//   input_delay          τ_applied(t) = u(t − d).
//   actuator_saturation  τ_applied = clamp(u, −limit, +limit).
//   input_gain           τ_applied = gain · u (actuator constant).
// A wrong physical parameter is not an effect: the diagnosis corrects it through the model's
// parameters (Model::with_parameters).
//
// Each effect is a component in its own file of problems/effects/ (the interface:
// problems/effects/effect.hpp); EffectModel sums the components of a model's effect list.
#pragma once

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "problems/model.hpp"

namespace flexinv {

class Field;

/// One effect as written in a model file: its type, what it acts on, and its parameters.
struct EffectSpec {
  std::string type;
  std::string input;   ///< input name (friction, electrics, delay, saturation, extra_mode)
  std::string sensor;  ///< sensor name (sensor_offset)
  std::vector<std::pair<std::string, double>> parameters;  ///< in the order of effect_parameters()
  std::vector<std::pair<std::string, double>> gains;       ///< extra_mode: sensor → gain

  double get(const std::string& name) const;
  void set(const std::string& name, double value);
};

/// Every effect identifier the library knows, in documentation order.
std::vector<std::string> effect_types();
/// A parameter of an effect type with its unit and valid range, required ones first.
struct EffectParameter {
  std::string name, unit;
  bool required = true;
  double fallback = 0;  ///< value when omitted (required == false)
  enum class Range { any, non_negative, positive, unit_interval } range = Range::positive;
};
/// The parameters of an effect type (throws InputError for an unknown type).
std::vector<EffectParameter> effect_parameters(const std::string& type);

/// Properties of an effect that decide which inversion methods can invert a model with it (each
/// method lists the ones it cannot: solvers/inversion/method.hpp).
enum class EffectProperty {
  nonlinear,          ///< adds nonlinear terms to the equations of motion
  no_unique_inverse,  ///< the motion does not determine the input everywhere
  actuator_dynamics,  ///< puts dynamics between the command and the joint it drives
  integrating_state,  ///< adds a coordinate that enters only through its rate (a zero eigenvalue)
};
/// A property of an effect type, and why the effect has it (the middle of a refusal message).
struct EffectPropertyReason {
  EffectProperty property;
  std::string why;
};
std::vector<EffectPropertyReason> effect_properties(const std::string& type);

/// Parses and checks the `effects:` list against the base model (input and sensor names exist,
/// values in range); errors name file, field, value and what was expected.
std::vector<EffectSpec> parse_effects(const Field& list, const Model& base);
/// The same checks (and defaults) on specs built in code, e.g. by the diagnosis; errors are
/// InputError naming the effect and the parameter.
void check_effects(std::vector<EffectSpec>& effects, const Model& base);

/// The input-signal effects of a list: delay and saturation per input.
struct InputEffects {
  std::vector<double> delay;  ///< [s] per input, 0 if none
  std::vector<double> limit;  ///< per input, +inf if none
  std::vector<double> gain;   ///< per input, 1 if none
  bool empty() const;
  /// Applied input for commanded samples u (rows × nu) at times t: delay by interpolation (the
  /// first sample is held before the record starts), then saturation, then gain.
  Mat apply(const Vec& t, const Mat& u) const;
  /// Commanded input that produces the required (applied) input: u_cmd(t) = u(t + d), the last
  /// sample held. Throws InfeasibleError naming the input, value and time where |u| > limit.
  Mat invert(const Vec& t, const Mat& u, const std::vector<std::string>& names) const;
};
InputEffects input_effects(const std::vector<EffectSpec>& effects, const Model& model);

/// A coordinate an effect adds on the actuator side of an input: the armature charge of
/// motor_electrical (its rate is the current) or the motor angle behind a backlash gap.
struct ActuatorState {
  enum Kind { charge, motor } kind;
  std::string input;
  int coord = -1;         ///< the added coordinate
  int joint = -1;         ///< the coordinate the input drives
  double half_width = 0;  ///< backlash: half the gap [rad or m]
  double inertia = 0;     ///< backlash: the motor's inertia (mass) behind the gap
};

class Effect;

/// Base model plus the components of the effects that change the equations of motion or the
/// sensors, applied in the order of their stages (problems/effects/effect.hpp).
class EffectModel : public ModelT<EffectModel> {
 public:
  EffectModel(std::shared_ptr<const Model> base, std::vector<EffectSpec> effects);
  ~EffectModel() override;

  const Model& base() const { return *base_; }

  template <class S>
  void residual_t(double t, const S* q, const S* v, const S* a, const S* u, S* r) const;
  template <class J>
  void residual_along_t(double t, const J* q, const J* v, const J* a, const J* u, J* r) const;
  template <class S>
  void outputs_t(const S* q, const S* v, const S* a, S* y) const;

  bool is_linear() const override { return linear_; }
  Mat mass_matrix(const Vec& q) const override;
  double kinetic_energy(const Vec& q, const Vec& v) const override;
  double potential_energy(const Vec& q) const override;
  double elastic_energy(const Vec& q) const override;
  Mat rigid_embedding() const override;
  std::vector<ModelParameter> parameters() const override { return base_->parameters(); }
  std::shared_ptr<Model> with_parameters(
      const std::vector<std::pair<std::string, double>>& values) const override;
  std::optional<Spring> spring(int input) const override { return base_->spring(input); }
  /// The base model's loops, on its own coordinates (the effects' ones come after them).
  int constraint_count() const override { return base_->constraint_count(); }
  std::array<double, 2> constraint_violation(const Vec& q, const Vec& v) const override {
    return base_->constraint_violation(q.head(base_->nq()), v.head(base_->nq()));
  }
  std::vector<ActuatorState> actuator_states() const;
  /// The same model without its backlash effects (and without input effects): the torque that
  /// crosses a gap is then the input itself. Its coordinates are these minus the motors.
  std::shared_ptr<const Model> without_backlash() const;

 private:
  /// residual_t, with the base model's residual along a motion if `along`.
  template <bool along, class S>
  void residual_with(double t, const S* q, const S* v, const S* a, const S* u, S* r) const;
  std::shared_ptr<const Model> base_;
  std::vector<EffectSpec> effects_;
  std::vector<std::unique_ptr<const Effect>> components_;  // by stage
  std::vector<size_t> component_spec_;                     // its index in effects_
  bool linear_ = false;
};

/// The actuator states of a model (none for a model without such effects).
std::vector<ActuatorState> actuator_states(const Model& model);

/// The base model alone if no effect changes its equations, else an EffectModel; either way with
/// the list attached (Model::effect_list).
std::shared_ptr<Model> with_effects(std::shared_ptr<Model> base,
                                    const std::vector<EffectSpec>& effects);

/// Coulomb friction of the model file on one coordinate (for inverse dynamics, where the motion
/// is known and the exact Karnopp law applies: τ_c sign(ω) when sliding, |ω| > dv; while stuck,
/// whatever torque balances the others, up to τ_s).
struct CoulombFriction {
  int coord;
  double tau_c, tau_s, dv;
  /// The smooth law the equations of motion use (see above).
  double smooth(double w) const;
};
std::vector<CoulombFriction> coulomb_frictions(const Model& model);

/// The model without its effects (the model itself if it has none that wrap it).
const Model& bare_model(const Model& model);

/// Input k's column of B = −∂r/∂u_k at the initial state (the generalized force of a unit input).
Vec input_column(const Model& model, int input);
/// The coordinate input k drives: the largest |∂r/∂u_k| entry at the initial state.
int actuated_coordinate(const Model& model, int input);

}  // namespace flexinv
