#include "problems/effects.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <sstream>

#include "problems/errors.hpp"
#include "problems/flexible_link.hpp"
#include "problems/serial_arm.hpp"
#include "problems/signal.hpp"
#include "problems/text.hpp"
#include "problems/yaml_field.hpp"

namespace flexinv {

namespace {

/// tanh through exp of a non-positive argument (no overflow), for every scalar.
template <class S>
S smooth_sign(const S& x) {
  using std::exp;
  if (value_of(x) >= 0) {
    S e = exp(-2.0 * x);
    return (1.0 - e) / (1.0 + e);
  }
  S e = exp(2.0 * x);
  return (e - 1.0) / (1.0 + e);
}

/// The smoothed Coulomb–Stribeck law at rate w, for every scalar:
/// tanh(w/dv) (τ_c + (τ_s − τ_c) exp(−(w/dv)²)).
template <class S>
S friction_law(const S& w, double tau_c, double tau_s, double dv) {
  using std::exp;
  const S x = w / dv;
  return smooth_sign(x) * (tau_c + (tau_s - tau_c) * exp(-(x * x)));
}

/// A ramp max(x, 0) rounded over |x| < h into a parabola (C¹, exactly zero for x ≤ −h, so a gap
/// passes no torque at all away from its flanks), and its slope.
template <class S>
S rounded_ramp(const S& x, double h) {
  if (value_of(x) <= -h) return S(0.0);
  if (value_of(x) >= h) return x;
  return (x + h) * (x + h) / (4 * h);
}
template <class S>
S rounded_step(const S& x, double h) {
  if (value_of(x) <= -h) return S(0.0);
  if (value_of(x) >= h) return S(1.0);
  return (x + h) / (2 * h);
}

}  // namespace

double EffectSpec::get(const std::string& name) const {
  for (const auto& [k, v] : parameters)
    if (k == name) return v;
  throw std::invalid_argument("effect " + type + " has no parameter " + name);
}

void EffectSpec::set(const std::string& name, double value) {
  for (auto& [k, v] : parameters)
    if (k == name) {
      v = value;
      return;
    }
  parameters.emplace_back(name, value);
}

const std::vector<std::string>& effect_types() {
  static const std::vector<std::string> t = {"coulomb_friction",    "viscous_friction",
                                             "input_delay",         "backlash",
                                             "extra_mode",          "amplitude_dependent_stiffness",
                                             "actuator_saturation", "motor_electrical",
                                             "sensor_offset"};
  return t;
}

const std::vector<EffectParameter>& effect_parameters(const std::string& type) {
  static const std::vector<EffectParameter> coulomb = {
      {"tau_c", "N m"}, {"tau_s", "N m", false, -1}, {"dv", "rad/s", false, 0.01}};
  static const std::vector<EffectParameter> viscous = {{"b", "N m s/rad"}};
  static const std::vector<EffectParameter> delay = {{"d", "s"}};
  static const std::vector<EffectParameter> backlash = {{"width", "rad"},
                                                        {"J_motor", "kg m^2"},
                                                        {"stiffness", "N m/rad", false, -1},
                                                        {"damping", "N m s/rad", false, -1}};
  static const std::vector<EffectParameter> mode = {
      {"frequency", "Hz"}, {"zeta", "-"}, {"input_gain", "1/(N m s^2)", false, 1.0}};
  static const std::vector<EffectParameter> stiffening = {{"kappa", "1/m^2"}};
  static const std::vector<EffectParameter> saturation = {{"limit", "input unit"}};
  static const std::vector<EffectParameter> electrical = {
      {"R", "Ohm"}, {"L", "H"}, {"k_t", "N m/A"}, {"k_e", "V s/rad"}};
  static const std::vector<EffectParameter> offset = {{"offset", "sensor unit"}};
  static const std::vector<EffectParameter> none;
  if (type == "coulomb_friction") return coulomb;
  if (type == "viscous_friction") return viscous;
  if (type == "input_delay") return delay;
  if (type == "backlash") return backlash;
  if (type == "extra_mode") return mode;
  if (type == "amplitude_dependent_stiffness") return stiffening;
  if (type == "actuator_saturation") return saturation;
  if (type == "motor_electrical") return electrical;
  if (type == "sensor_offset") return offset;
  return none;
}

std::vector<EffectSpec> parse_effects(const Field& list, const Model& base) {
  std::vector<EffectSpec> out;
  if (!list.defined()) return out;
  if (!list.is_sequence())
    list.fail("expected a list of effects, e.g. - {type: viscous_friction, b: 0.01}");
  std::set<std::string> electrical_inputs;
  for (const Field& f : list.items()) {
    if (!f.is_map()) f.fail("expected a map {type: <effect>, ...}");
    EffectSpec e;
    e.type = f.required("type").one_of(effect_types());
    const auto& params = effect_parameters(e.type);
    std::set<std::string> keys = {"type"};
    for (const auto& p : params) keys.insert(p.name);
    const bool per_input =
        e.type != "sensor_offset" &&
        (e.type != "amplitude_dependent_stiffness" || base.type() == "serial_arm");
    if (per_input) keys.insert("input");
    if (e.type == "sensor_offset") keys.insert("sensor");
    if (e.type == "extra_mode") keys.insert("gains");
    f.only_keys(keys);
    if (per_input) {
      if (f.has("input")) {
        e.input = f["input"].text();
        if (base.input_index(e.input) < 0) {
          std::string names;
          for (const auto& n : base.inputs()) names += (names.empty() ? "" : ", ") + n;
          f["input"].fail("unknown input; the model's inputs are " + names);
        }
      } else {
        e.input = base.inputs().at(0);
        if (base.nu() > 1)
          f.fail("this model has several inputs: say which one with input: <name>");
      }
    }
    if (e.type == "sensor_offset") {
      e.sensor = f.required("sensor").text();
      if (base.sensor_index(e.sensor) < 0) f["sensor"].fail("unknown sensor of this model");
    }
    if (e.type == "amplitude_dependent_stiffness" && base.type() != "flexible_link" &&
        base.type() != "serial_arm")
      f["type"].fail(
          "amplitude_dependent_stiffness is available for flexible_link models (the "
          "beam) and serial_arm models (an elastic joint's spring)");
    if (e.type == "amplitude_dependent_stiffness" && base.type() == "serial_arm") {
      const auto& arm = dynamic_cast<const SerialArm&>(base);
      const int m = actuated_coordinate(base, base.input_index(e.input));
      bool elastic = false;
      for (int i = 0; i < arm.links(); ++i) elastic = elastic || arm.motor_index(i) == m;
      if (!elastic)
        f["input"].fail("amplitude_dependent_stiffness needs an elastic joint; input " + e.input +
                        " drives a rigid one");
    }
    for (const auto& p : params) {
      double x;
      if (!f.has(p.name)) {
        if (p.required) f.required(p.name);
        x = p.fallback;
      } else if (p.name == "offset" || p.name == "kappa") {
        x = f[p.name].number(p.unit);
      } else if (p.name == "d" || p.name == "tau_c" || p.name == "tau_s" || p.name == "b" ||
                 p.name == "k_e") {
        x = f[p.name].non_negative(p.unit);
      } else if (p.name == "zeta") {
        x = f[p.name].in_range(0.0, 1.0, p.unit);
      } else {
        x = f[p.name].positive(p.unit);
      }
      e.parameters.emplace_back(p.name, x);
    }
    if (e.type == "coulomb_friction" && e.get("tau_s") < 0) e.set("tau_s", e.get("tau_c"));
    if (e.type == "backlash") {
      // A stiff contact by default: 200 Hz against the motor inertia, half-critically damped.
      if (e.get("stiffness") < 0)
        e.set("stiffness", e.get("J_motor") * std::pow(2 * M_PI * 200, 2));
      if (e.get("damping") < 0) e.set("damping", std::sqrt(e.get("stiffness") * e.get("J_motor")));
    }
    if (e.type == "backlash" || e.type == "motor_electrical") {
      if (!electrical_inputs.insert(e.input).second)
        f["input"].fail(
            "one motor_electrical or backlash effect per input (they both take over "
            "the actuator side of the input)");
    }
    if (e.type == "motor_electrical" && !(e.get("R") > 0))
      f["R"].fail("the armature resistance must be > 0 [Ohm]");
    if (e.type == "extra_mode") {
      if (!f.has("gains") || !f["gains"].is_map() || f["gains"].size() == 0)
        f.fail("extra_mode needs gains: {<sensor>: <gain>, ...} (how the mode shows in sensors)");
      std::set<std::string> seen;
      const Field gains = f["gains"];
      const YAML::Node gain_map = gains.node();  // a copy: the range must outlive the loop
      for (const auto& kv : gain_map) {
        if (!kv.first.IsScalar()) f["gains"].fail("keys must be sensor names");
        std::string s = kv.first.as<std::string>();
        if (base.sensor_index(s) < 0) f["gains"].fail("unknown sensor '" + s + "'");
        if (!seen.insert(s).second) f["gains"].fail("sensor '" + s + "' given twice");
        e.gains.emplace_back(s, f["gains"][s].number());
      }
    }
    out.push_back(std::move(e));
  }
  return out;
}

bool InputEffects::empty() const {
  for (double d : delay)
    if (d != 0) return false;
  for (double l : limit)
    if (std::isfinite(l)) return false;
  return true;
}

namespace {
/// Column k of u read at t + shift (linear, end values held).
Vec shifted(const Vec& t, const Mat& u, int k, double shift) {
  SampledSignal sig(t, u.col(k), Interpolation::linear);
  Vec out(t.size());
  for (Eigen::Index i = 0; i < t.size(); ++i) sig.eval(t(i) + shift, &out(i));
  return out;
}
}  // namespace

Mat InputEffects::apply(const Vec& t, const Mat& u) const {
  Mat out = u;
  for (int k = 0; k < u.cols(); ++k) {
    if (k < static_cast<int>(delay.size()) && delay[k] != 0)
      out.col(k) = shifted(t, u, k, -delay[k]);
    if (k < static_cast<int>(limit.size()) && std::isfinite(limit[k]))
      out.col(k) = out.col(k).cwiseMax(-limit[k]).cwiseMin(limit[k]);
  }
  return out;
}

Mat InputEffects::invert(const Vec& t, const Mat& u, const std::vector<std::string>& names) const {
  Mat out = u;
  for (int k = 0; k < u.cols(); ++k) {
    if (k < static_cast<int>(limit.size()) && std::isfinite(limit[k])) {
      Eigen::Index i;
      double peak = u.col(k).cwiseAbs().maxCoeff(&i);
      if (peak > limit[k])
        throw InfeasibleError("input " + names.at(k) + " needs " + num_text(u(i, k)) + " at t = " +
                              num_text(t(i)) + " s, beyond its actuator_saturation limit ±" +
                              num_text(limit[k]) + ": slow the path down or raise the limit");
    }
    if (k < static_cast<int>(delay.size()) && delay[k] != 0)
      out.col(k) = shifted(t, u, k, delay[k]);
  }
  return out;
}

InputEffects input_effects(const std::vector<EffectSpec>& effects, const Model& model) {
  InputEffects ie;
  ie.delay.assign(model.nu(), 0.0);
  ie.limit.assign(model.nu(), std::numeric_limits<double>::infinity());
  for (const auto& e : effects) {
    if (e.type == "input_delay") ie.delay[model.input_index(e.input)] += e.get("d");
    if (e.type == "actuator_saturation")
      ie.limit[model.input_index(e.input)] =
          std::min(ie.limit[model.input_index(e.input)], e.get("limit"));
  }
  return ie;
}

double CoulombFriction::smooth(double w) const { return friction_law(w, tau_c, tau_s, dv); }

const Model& bare_model(const Model& model) {
  if (auto* em = dynamic_cast<const EffectModel*>(&model)) return em->base();
  return model;
}

std::vector<CoulombFriction> coulomb_frictions(const Model& model) {
  std::vector<CoulombFriction> out;
  const Model* base = &bare_model(model);
  for (const auto& e : model.effect_list())
    if (e.type == "coulomb_friction")
      out.push_back({actuated_coordinate(*base, base->input_index(e.input)), e.get("tau_c"),
                     e.get("tau_s"), e.get("dv")});
  return out;
}

int actuated_coordinate(const Model& model, int input) {
  Mat du;
  Vec a = Vec::Zero(model.nq()), u = Vec::Zero(model.nu());
  model.residual_jacobians(0.0, model.initial_q(), model.initial_v(), a, u, nullptr, nullptr,
                           nullptr, &du);
  int j;
  du.col(input).cwiseAbs().maxCoeff(&j);
  return j;
}

EffectModel::EffectModel(std::shared_ptr<const Model> base, std::vector<EffectSpec> effects)
    : base_(std::move(base)), effects_(std::move(effects)) {
  const Model& B = *base_;
  name_ = B.name();
  type_ = B.type();
  coordinates_ = B.coordinates();
  coordinate_units_ = B.coordinate_units();
  inputs_ = B.inputs();
  input_units_ = B.input_units();
  sensors_ = B.sensors();
  bool nonlinear = !B.is_linear();
  std::vector<double> extra_q0;
  for (const auto& e : effects_) {
    const int k = e.input.empty() ? -1 : B.input_index(e.input);
    if (e.type == "coulomb_friction" || e.type == "viscous_friction") {
      Friction f{actuated_coordinate(B, k), 0, 0, 1, 0};
      if (e.type == "coulomb_friction") {
        f.tau_c = e.get("tau_c");
        f.tau_s = e.get("tau_s");
        f.dv = e.get("dv");
        nonlinear = true;
      } else {
        f.b = e.get("b");
      }
      friction_.push_back(f);
    } else if (e.type == "motor_electrical") {
      Electric m{k,
                 actuated_coordinate(B, k),
                 static_cast<int>(coordinates_.size()),
                 e.get("R"),
                 e.get("L"),
                 e.get("k_t"),
                 e.get("k_e")};
      electric_.push_back(m);
      coordinates_.push_back("charge_" + e.input);
      coordinate_units_.push_back("C");
      input_units_[k] = "V";
    } else if (e.type == "extra_mode") {
      Mode m{k,
             static_cast<int>(coordinates_.size()),
             2 * M_PI * e.get("frequency"),
             e.get("zeta"),
             e.get("input_gain"),
             {}};
      for (const auto& [s, g] : e.gains) m.gains.emplace_back(B.sensor_index(s), g);
      modes_.push_back(m);
      coordinates_.push_back("extra_mode_" + std::to_string(modes_.size()));
      coordinate_units_.push_back("-");
    } else if (e.type == "amplitude_dependent_stiffness" && B.type() == "serial_arm") {
      // The elastic joint whose motor this input drives: spring k d, d = θ_m / G − θ.
      const auto& arm = dynamic_cast<const SerialArm&>(B);
      const int m = actuated_coordinate(B, k);
      for (int i = 0; i < arm.links(); ++i)
        if (arm.motor_index(i) == m)
          springs_.push_back({e.get("kappa"), arm.params().joints[i].stiffness,
                              arm.params().joints[i].gear_ratio, m, arm.theta_index(i)});
      nonlinear = true;
    } else if (e.type == "amplitude_dependent_stiffness") {
      const auto& link = dynamic_cast<const FlexibleLink&>(B);
      const int n = link.nq() - 1;
      stiffening_.push_back({e.get("kappa"), link.K().bottomRightCorner(n, n),
                             link.deflection_row(link.params().beam.L, 0)});
      nonlinear = true;
    } else if (e.type == "sensor_offset") {
      offsets_.emplace_back(B.sensor_index(e.sensor), e.get("offset"));
    } else if (e.type == "backlash") {
      const double b = 0.5 * e.get("width");
      Gap g{k,
            actuated_coordinate(B, k),
            static_cast<int>(coordinates_.size()),
            b,
            e.get("J_motor"),
            e.get("stiffness"),
            e.get("damping"),
            0.02 * b};
      gaps_.push_back(g);
      coordinates_.push_back("backlash_" + e.input);
      coordinate_units_.push_back(B.coordinate_units()[g.coord]);
      nonlinear = true;
    }
  }
  if (nq() > kMaxCoordinates) throw InputError("model " + name_ + ": too many coordinates");
  q0_ = Vec::Zero(nq());
  v0_ = Vec::Zero(nq());
  q0_.head(B.nq()) = B.initial_q();
  v0_.head(B.nq()) = B.initial_v();
  for (const Gap& g : gaps_) {  // the motor starts where the joint is, in the middle of the gap
    q0_(g.motor) = q0_(g.coord);
    v0_(g.motor) = v0_(g.coord);
  }
  linear_ = !nonlinear;
}

template <class S>
void EffectModel::residual_t(double t, const S* q, const S* v, const S* a, const S* u, S* r) const {
  residual_with<false>(t, q, v, a, u, r);
}

// The effects' terms are pointwise in (q, v, a, u), so along a motion they hold coefficient by
// coefficient and only the base model's part changes.
template <class J>
void EffectModel::residual_along_t(double t, const J* q, const J* v, const J* a, const J* u,
                                   J* r) const {
  residual_with<true>(t, q, v, a, u, r);
}

template <bool along, class S>
void EffectModel::residual_with(double t, const S* q, const S* v, const S* a, const S* u,
                                S* r) const {
  S ub[kMaxCoordinates];
  for (int k = 0; k < nu(); ++k) ub[k] = u[k];
  for (const Electric& m : electric_) ub[m.input] = m.k_t * v[m.charge];
  S gear[kMaxCoordinates];
  for (size_t i = 0; i < gaps_.size(); ++i) {
    // Dead zone of half-width b with rounded flanks, and its slope (the contact gate).
    const Gap& g = gaps_[i];
    const S d = q[g.motor] - q[g.coord], w = v[g.motor] - v[g.coord];
    const S dz = rounded_ramp(S(d - g.b), g.eps) - rounded_ramp(S(-d - g.b), g.eps);
    const S gate = rounded_step(S(d - g.b), g.eps) + rounded_step(S(-d - g.b), g.eps);
    gear[i] = g.k * dz + g.c * gate * w;
    ub[g.input] = gear[i];
  }
  if constexpr (along)
    base_->residual_along(t, q, v, a, ub, r);
  else
    base_->residual(t, q, v, a, ub, r);
  for (size_t i = 0; i < gaps_.size(); ++i) {
    const Gap& g = gaps_[i];
    r[g.motor] = g.Jm * a[g.motor] + gear[i] - u[g.input];
  }
  for (const Friction& f : friction_) {
    const S& w = v[f.coord];
    if (f.b != 0) r[f.coord] += f.b * w;
    if (f.tau_c != 0 || f.tau_s != 0) r[f.coord] += friction_law(w, f.tau_c, f.tau_s, f.dv);
  }
  for (const Stiffening& s : stiffening_) {
    const int n = static_cast<int>(s.K_e.rows());
    S w(0.0);
    for (int i = 0; i < n; ++i) w += s.tip(i) * q[1 + i];
    S factor = s.kappa * w * w;
    for (int i = 0; i < n; ++i) {
      S f(0.0);
      for (int j = 0; j < n; ++j) f += s.K_e(i, j) * q[1 + j];
      r[1 + i] += factor * f;
    }
  }
  for (const JointSpring& j : springs_) {
    // Extra spring force κ d² · k d on both ends of the joint spring.
    const S d = q[j.motor] / j.gear - q[j.link];
    const S f = j.kappa * d * d * (j.k * d);
    r[j.motor] += f / j.gear;
    r[j.link] -= f;
  }
  for (const Electric& m : electric_)
    r[m.charge] = m.L * a[m.charge] + m.R * v[m.charge] + m.k_e * v[m.coord] - u[m.input];
  for (const Mode& m : modes_)
    r[m.coord] = a[m.coord] + 2.0 * m.zeta * m.omega * v[m.coord] + m.omega * m.omega * q[m.coord] -
                 m.gain_u * ub[m.input];
}

template <class S>
void EffectModel::outputs_t(const S* q, const S* v, const S* a, S* y) const {
  base_->outputs(q, v, a, y);
  for (const Mode& m : modes_)
    for (const auto& [s, g] : m.gains) y[s] += g * q[m.coord];
  for (const auto& [s, o] : offsets_) y[s] += o;
}

Mat EffectModel::mass_matrix(const Vec& q) const {
  Mat M = Mat::Zero(nq(), nq());
  const int nb = base_->nq();
  M.topLeftCorner(nb, nb) = base_->mass_matrix(q.head(nb));
  for (const Electric& m : electric_) M(m.charge, m.charge) = m.L;
  for (const Mode& m : modes_) M(m.coord, m.coord) = 1.0;
  for (const Gap& g : gaps_) M(g.motor, g.motor) = g.Jm;
  return M;
}

double EffectModel::kinetic_energy(const Vec& q, const Vec& v) const {
  const int nb = base_->nq();
  double T = base_->kinetic_energy(q.head(nb), v.head(nb));
  for (const Electric& m : electric_) T += 0.5 * m.L * v(m.charge) * v(m.charge);
  for (const Mode& m : modes_) T += 0.5 * v(m.coord) * v(m.coord);
  for (const Gap& g : gaps_) T += 0.5 * g.Jm * v(g.motor) * v(g.motor);
  return T;
}

std::vector<ActuatorState> EffectModel::actuator_states() const {
  std::vector<ActuatorState> out;
  for (const Electric& m : electric_)
    out.push_back({ActuatorState::charge, inputs_[m.input], m.charge, m.coord});
  for (const Gap& g : gaps_)
    out.push_back({ActuatorState::motor, inputs_[g.input], g.motor, g.coord, g.b, g.Jm});
  return out;
}

std::shared_ptr<const Model> EffectModel::without_backlash() const {
  std::vector<EffectSpec> kept;
  for (const EffectSpec& e : effects_)
    if (e.type != "backlash" && e.type != "input_delay" && e.type != "actuator_saturation")
      kept.push_back(e);
  // Attached too: the comparison reads the effect list (the exact Karnopp law of a friction).
  auto m = std::make_shared<EffectModel>(base_, kept);
  m->attach_effects(std::move(kept));
  return m;
}

std::vector<ActuatorState> actuator_states(const Model& model) {
  if (auto* em = dynamic_cast<const EffectModel*>(&model)) return em->actuator_states();
  return {};
}

double EffectModel::elastic_energy(const Vec& q) const {
  double V = base_->elastic_energy(q.head(base_->nq()));
  for (const JointSpring& j : springs_) {  // ∫ κ k d³ dd
    const double d = q(j.motor) / j.gear - q(j.link);
    V += 0.25 * j.kappa * j.k * d * d * d * d;
  }
  for (const Gap& g : gaps_) {
    const double d = q(g.motor) - q(g.coord),
                 dz = std::abs(d) > g.b ? d - std::copysign(g.b, d) : 0.0;
    V += 0.5 * g.k * dz * dz;
  }
  for (const Mode& m : modes_) V += 0.5 * m.omega * m.omega * q(m.coord) * q(m.coord);
  for (const Stiffening& s : stiffening_) {
    const int n = static_cast<int>(s.K_e.rows());
    Vec e = q.segment(1, n);
    double w = s.tip.dot(e);
    // ∫ κ w² (K e) de along the ray: the hardening term is not a gradient in general; report the
    // energy of the scaled springs at this amplitude.
    V += 0.5 * s.kappa * w * w * e.dot(s.K_e * e);
  }
  return V;
}

double EffectModel::potential_energy(const Vec& q) const {
  return base_->potential_energy(q.head(base_->nq())) + elastic_energy(q) -
         base_->elastic_energy(q.head(base_->nq()));
}

Mat EffectModel::rigid_embedding() const {
  Mat Tb = base_->rigid_embedding();
  Mat T = Mat::Zero(nq(), Tb.cols());
  T.topRows(base_->nq()) = Tb;
  for (const Gap& g : gaps_) T.row(g.motor) = Tb.row(g.coord);  // rigid: the gap closed
  return T;
}

std::shared_ptr<Model> with_effects(std::shared_ptr<Model> base,
                                    const std::vector<EffectSpec>& effects) {
  std::shared_ptr<Model> m = base;
  for (const auto& e : effects)
    if (e.type != "input_delay" && e.type != "actuator_saturation") {
      m = std::make_shared<EffectModel>(base, effects);
      break;
    }
  m->attach_effects(effects);
  return m;
}

const std::vector<EffectSpec>& Model::effect_list() const {
  static const std::vector<EffectSpec> none;
  return effects_ ? *effects_ : none;
}

void Model::attach_effects(std::vector<EffectSpec> effects) {
  effects_ = std::make_shared<const std::vector<EffectSpec>>(std::move(effects));
}

#define FLEXINV_MODEL_CLASS EffectModel
#define FLEXINV_MODEL_HAS_ALONG
#include "problems/model_instantiate.inc"

}  // namespace flexinv
