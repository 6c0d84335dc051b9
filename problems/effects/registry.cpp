// The effect registry (one line per effect type) and what is generic over every type: the
// `effects:` parser of model files, the same checks on specs built in code, and the lookups.
#include <map>
#include <set>

#include "problems/effects/effect.hpp"
#include "problems/errors.hpp"
#include "problems/text.hpp"
#include "problems/yaml_field.hpp"

namespace flexinv {

const EffectType& coulomb_friction_type();
const EffectType& viscous_friction_type();
const EffectType& input_delay_type();
const EffectType& backlash_type();
const EffectType& extra_mode_type();
const EffectType& amplitude_dependent_stiffness_type();
const EffectType& actuator_saturation_type();
const EffectType& motor_electrical_type();
const EffectType& sensor_offset_type();
const EffectType& input_gain_type();
const EffectType& sensor_gain_type();
const EffectType& joint_pd_type();

const std::vector<const EffectType*>& effect_registry() {
  static const std::vector<const EffectType*> all = {
      &coulomb_friction_type(),    &viscous_friction_type(),
      &input_delay_type(),         &backlash_type(),
      &extra_mode_type(),          &amplitude_dependent_stiffness_type(),
      &actuator_saturation_type(), &input_gain_type(),
      &motor_electrical_type(),    &joint_pd_type(),
      &sensor_gain_type(),         &sensor_offset_type()};
  return all;
}

const EffectType* find_effect_type(const std::string& name) {
  for (const EffectType* t : effect_registry())
    if (t->name() == name) return t;
  return nullptr;
}

std::vector<std::string> effect_types() {
  std::vector<std::string> names;
  for (const EffectType* t : effect_registry()) names.push_back(t->name());
  return names;
}

namespace {
const EffectType& type_of(const std::string& name) {
  const EffectType* t = find_effect_type(name);
  if (!t)
    throw InputError("unknown effect type '" + name + "' (known: " + join(effect_types()) + ")");
  return *t;
}

std::string range_text(EffectParameter::Range r) {
  switch (r) {
    case EffectParameter::Range::non_negative:
      return "must be >= 0";
    case EffectParameter::Range::positive:
      return "must be > 0";
    case EffectParameter::Range::unit_interval:
      return "must be between 0 and 1";
    case EffectParameter::Range::any:
      break;
  }
  return "must be a finite number";
}

bool in_range(EffectParameter::Range r, double x) {
  if (!std::isfinite(x)) return false;
  switch (r) {
    case EffectParameter::Range::non_negative:
      return x >= 0;
    case EffectParameter::Range::positive:
      return x > 0;
    case EffectParameter::Range::unit_interval:
      return x >= 0 && x <= 1;
    case EffectParameter::Range::any:
      break;
  }
  return true;
}

double read_parameter(const Field& f, const EffectParameter& p) {
  const Field x = f[p.name];
  switch (p.range) {
    case EffectParameter::Range::any:
      return x.number(p.unit);
    case EffectParameter::Range::non_negative:
      return x.non_negative(p.unit);
    case EffectParameter::Range::unit_interval:
      return x.in_range(0.0, 1.0, p.unit);
    case EffectParameter::Range::positive:
      break;
  }
  return x.positive(p.unit);
}

// The input an effect acts on: named, or the only one.
void read_target(const Field& f, const EffectType& type, EffectSpec& e, const Model& base) {
  if (type.target() == EffectType::Target::sensor) {
    e.sensor = f.required("sensor").text();
    if (base.sensor_index(e.sensor) < 0) f["sensor"].fail("unknown sensor of this model");
    return;
  }
  if (f.has("input")) {
    e.input = f["input"].text();
    if (base.input_index(e.input) < 0)
      f["input"].fail("unknown input; the model's inputs are " + join(base.inputs()));
    return;
  }
  if (base.nu() > 1) f.fail("this model has several inputs: say which one with input: <name>");
  // An input effect names the input it acts on; a spring effect without one is on the only
  // spring (the beam of a flexible link).
  if (type.target() == EffectType::Target::input) e.input = base.inputs().at(0);
}

// At most one effect per input that takes over its actuator side.
void check_owners(const std::vector<EffectSpec>& list, const Model& base,
                  const std::function<void(size_t, const std::string&)>& fail) {
  std::map<int, size_t> owner;
  for (size_t i = 0; i < list.size(); ++i) {
    if (!type_of(list[i].type).owns_actuator()) continue;
    const int k = spec_input(list[i], base);
    const auto [it, fresh] = owner.emplace(k, i);
    if (fresh) continue;
    const std::string& first = list[it->second].type;
    fail(i, "one " + (first == list[i].type ? first : list[i].type + " or " + first) +
                " effect per input (both take over the actuator side of input " +
                base.inputs()[static_cast<size_t>(k)] + ")");
  }
}

}  // namespace

std::vector<EffectParameter> effect_parameters(const std::string& type) {
  return type_of(type).parameters();
}

std::vector<EffectPropertyReason> effect_properties(const std::string& type) {
  const EffectType* t = find_effect_type(type);
  return t ? t->properties() : std::vector<EffectPropertyReason>{};
}

std::vector<EffectSpec> parse_effects(const Field& list, const Model& base) {
  std::vector<EffectSpec> out;
  if (!list.defined()) return out;
  if (!list.is_sequence())
    list.fail("expected a list of effects, e.g. - {type: viscous_friction, b: 0.01}");
  std::vector<Field> fields = list.items();
  for (const Field& f : fields) {
    if (!f.is_map()) f.fail("expected a map {type: <effect>, ...}");
    EffectSpec e;
    e.type = f.required("type").one_of(effect_types());
    const EffectType& type = type_of(e.type);
    std::set<std::string> keys = {"type"};
    for (const auto& p : type.parameters()) keys.insert(p.name);
    keys.insert(type.target() == EffectType::Target::sensor ? "sensor" : "input");
    for (const auto& k : type.extra_keys()) keys.insert(k);
    f.only_keys(keys);
    read_target(f, type, e, base);
    for (const auto& p : type.parameters()) {
      if (!f.has(p.name) && p.required) f.required(p.name);
      e.parameters.emplace_back(p.name, f.has(p.name) ? read_parameter(f, p) : p.fallback);
    }
    type.parse_extra(f, e, base);
    type.complete(e, base, [&](const std::string& key, const std::string& what) {
      (key.empty() ? f : f[key]).fail(what);
    });
    out.push_back(std::move(e));
  }
  check_owners(out, base,
               [&](size_t i, const std::string& what) { fields[i]["input"].fail(what); });
  return out;
}

void check_effects(std::vector<EffectSpec>& list, const Model& base) {
  for (EffectSpec& e : list) {
    const EffectType& type = type_of(e.type);
    const std::string where = "effect " + e.type;
    auto fail = [&](const std::string& key, const std::string& what) {
      throw InputError(where + (key.empty() ? "" : ": " + key) + ": " + what);
    };
    if (type.target() == EffectType::Target::sensor && base.sensor_index(e.sensor) < 0)
      fail("sensor", "'" + e.sensor + "' is not a sensor of the model");
    if (type.target() != EffectType::Target::sensor && !e.input.empty() &&
        base.input_index(e.input) < 0)
      fail("input", "'" + e.input + "' is not an input of the model");
    for (const auto& p : type.parameters()) {
      bool given = false;
      for (const auto& [k, v] : e.parameters) given = given || k == p.name;
      if (!given && p.required) fail(p.name, "missing");
      if (!given) e.set(p.name, p.fallback);
      const double x = e.get(p.name);
      if (given && !in_range(p.range, x)) fail(p.name + " = " + num_text(x), range_text(p.range));
    }
    type.complete(e, base, fail);
  }
  check_owners(list, base, [&](size_t i, const std::string& what) {
    throw InputError("effect " + list[i].type + ": " + what);
  });
}

}  // namespace flexinv
