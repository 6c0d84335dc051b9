// The component interface of effects (problems/effects.hpp is the public face).
//
// Every effect is two classes in its own file of this folder:
//   * an EffectType — the registry entry: its name, its parameters with units and valid ranges,
//     what it acts on (an input, a sensor, the spring an input drives), its properties (which
//     decide the methods that can invert it), the checks and defaults that need the base model,
//     and the component it builds;
//   * an Effect — the component bound to one base model: the coordinates it adds, its terms in
//     the equations of motion and in the sensors, written once as templates over the scalar
//     (EffectT bridges them to the per-scalar virtual functions, as ModelT does for models), its
//     mass-matrix entries, energies, rigid embedding and actuator state.
// EffectModel (effects.hpp) sums the components of a model's effect list; the input-signal effects
// (delay, saturation) have no component and act through InputEffects instead.
#pragma once

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "problems/effects.hpp"

namespace flexinv {

/// A rejection of one field of an effect: fail(key, what) throws; key "" means the effect itself.
using EffectFail = std::function<void(const std::string& key, const std::string& what)>;

class Effect;

class EffectType {
 public:
  enum class Target { input, sensor, spring };
  virtual ~EffectType() = default;
  virtual std::string name() const = 0;
  /// In the order of EffectSpec::parameters; the file may omit those with required == false.
  virtual std::vector<EffectParameter> parameters() const = 0;
  virtual Target target() const { return Target::input; }
  virtual std::vector<EffectPropertyReason> properties() const { return {}; }
  /// Acts on the input signal before the model sees it: no component, InputEffects instead.
  virtual bool on_input_signal() const { return false; }
  /// Takes over the actuator side of its input (at most one such effect per input).
  virtual bool owns_actuator() const { return false; }
  /// Keys of its map beyond type, target and parameters (extra_mode: gains).
  virtual std::vector<std::string> extra_keys() const { return {}; }
  /// Reads the extra keys (called by the file parser after the parameters).
  virtual void parse_extra(const Field&, EffectSpec&, const Model&) const {}
  /// Checks that need the base model, and defaults that depend on other parameters.
  virtual void complete(EffectSpec&, const Model&, const EffectFail&) const {}
  /// The component on `base`; its added coordinates start at index `first`. Null for
  /// input-signal effects.
  virtual std::unique_ptr<Effect> bind(const EffectSpec& spec, const Model& base,
                                       int first) const = 0;
  /// Input-signal effects: adds this one to `ie`.
  virtual void add_to(InputEffects&, const EffectSpec&, const Model&) const {}
  /// The order EffectModel applies components in, whatever the file's order (so that sums on
  /// one coordinate do not depend on it): actuator side, forces on the base coordinates, added
  /// rows, sensor terms.
  virtual int stage() const { return 1; }
};

/// Every effect type, in documentation order (problems/effects/registry.cpp).
const std::vector<const EffectType*>& effect_registry();
/// The type of that name, or null.
const EffectType* find_effect_type(const std::string& name);

// Per-scalar hooks of a component (one overload per scalar of model.hpp's lists).
#define FLEXINV_EFFECT_DECLARE_RESIDUAL(S)                                                     \
  /** The base model's input ub where this effect takes over the actuator side. */             \
  virtual void actuate(const S* q, const S* v, const S* u, S* ub) const;                       \
  /** Its terms in r: forces on base coordinates, the rows of its own coordinates. */          \
  virtual void add_residual(const S* q, const S* v, const S* a, const S* u, const S* ub, S* r) \
      const;
#define FLEXINV_EFFECT_DECLARE_OUTPUTS(S) \
  virtual void add_outputs(const S* q, const S* v, const S* a, S* y) const;

class Effect {
 public:
  struct Coordinate {
    std::string name, unit;
    bool numbered = false;  ///< named <name>_<k>, k counting the coordinates of that name from 1
  };
  virtual ~Effect() = default;
  virtual std::vector<Coordinate> coordinates() const { return {}; }
  virtual bool linear() const { return true; }
  /// Changes the units of the model's inputs it redefines (motor_electrical: volts).
  virtual void input_units(std::vector<std::string>&) const {}
  FLEXINV_RESIDUAL_SCALARS(FLEXINV_EFFECT_DECLARE_RESIDUAL)
  FLEXINV_OUTPUT_SCALARS(FLEXINV_EFFECT_DECLARE_OUTPUTS)
  /// Its entries of the mass matrix ∂r/∂a (the base block is set already).
  virtual void add_mass(Mat&) const {}
  virtual double kinetic_energy(const Vec&, const Vec&) const { return 0; }
  virtual double elastic_energy(const Vec&) const { return 0; }
  /// Rows of its coordinates in the rigid embedding (the base rows are set already).
  virtual void embed_rigid(Mat&) const {}
  /// Where its coordinates start (q0, v0 hold the base model's start already).
  virtual void initial_state(Vec&, Vec&) const {}
  virtual std::optional<ActuatorState> actuator_state() const { return std::nullopt; }
};

/// Bridges a component's templated terms to the virtual hooks. Derived implements any of
///   template <class S> void actuate_t(const S* q, const S* v, const S* u, S* ub) const;
///   template <class S> void residual_t(const S* q, const S* v, const S* a, const S* u,
///                                      const S* ub, S* r) const;
///   template <class S> void outputs_t(const S* q, const S* v, const S* a, S* y) const;
/// (the others do nothing).
template <class Derived>
class EffectT : public Effect {
 public:
#define FLEXINV_EFFECT_OVERRIDE_RESIDUAL(S)                                                   \
  void actuate(const S* q, const S* v, const S* u, S* ub) const override {                    \
    if constexpr (requires { self().actuate_t(q, v, u, ub); }) self().actuate_t(q, v, u, ub); \
  }                                                                                           \
  void add_residual(const S* q, const S* v, const S* a, const S* u, const S* ub, S* r)        \
      const override {                                                                        \
    if constexpr (requires { self().residual_t(q, v, a, u, ub, r); })                         \
      self().residual_t(q, v, a, u, ub, r);                                                   \
  }
#define FLEXINV_EFFECT_OVERRIDE_OUTPUTS(S)                                                  \
  void add_outputs(const S* q, const S* v, const S* a, S* y) const override {               \
    if constexpr (requires { self().outputs_t(q, v, a, y); }) self().outputs_t(q, v, a, y); \
  }
  FLEXINV_RESIDUAL_SCALARS(FLEXINV_EFFECT_OVERRIDE_RESIDUAL)
  FLEXINV_OUTPUT_SCALARS(FLEXINV_EFFECT_OVERRIDE_OUTPUTS)
#undef FLEXINV_EFFECT_OVERRIDE_RESIDUAL
#undef FLEXINV_EFFECT_OVERRIDE_OUTPUTS

 private:
  const Derived& self() const { return static_cast<const Derived&>(*this); }
};

/// An effect type whose component needs nothing but its spec (one class per effect file).
template <class Component>
std::unique_ptr<Effect> bind_component(const EffectSpec& spec, const Model& base, int first) {
  return std::make_unique<Component>(spec, base, first);
}

/// The index of the spec's input in the base model (its first input when the spec names none).
int spec_input(const EffectSpec& spec, const Model& base);

}  // namespace flexinv
