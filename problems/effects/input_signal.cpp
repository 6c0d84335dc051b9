// Effects on the input signal, applied before the model sees the input (InputEffects), in this
// order whatever the file's:
//   input_delay          τ_applied(t) = u(t − d);
//   actuator_saturation  τ_applied = clamp(u, −limit, +limit) (the limit is on the command);
//   input_gain           τ_applied = gain · u (an actuator constant off by that factor: a
//                        current amplifier's or motor's torque constant, a gear efficiency).
#include <algorithm>
#include <cmath>
#include <limits>

#include "problems/effects/effect.hpp"
#include "problems/errors.hpp"
#include "problems/signal.hpp"
#include "problems/text.hpp"

namespace flexinv {

namespace {

class DelayType final : public EffectType {
 public:
  std::string name() const override { return "input_delay"; }
  std::vector<EffectParameter> parameters() const override {
    return {{"d", "s", true, 0, EffectParameter::Range::non_negative}};
  }
  bool on_input_signal() const override { return true; }
  std::unique_ptr<Effect> bind(const EffectSpec&, const Model&, int) const override {
    return nullptr;
  }
  void add_to(InputEffects& ie, const EffectSpec& e, const Model& model) const override {
    ie.delay[spec_input(e, model)] += e.get("d");
  }
};

class SaturationType final : public EffectType {
 public:
  std::string name() const override { return "actuator_saturation"; }
  std::vector<EffectParameter> parameters() const override {
    return {{"limit", "input unit", true, 0, EffectParameter::Range::positive}};
  }
  bool on_input_signal() const override { return true; }
  std::unique_ptr<Effect> bind(const EffectSpec&, const Model&, int) const override {
    return nullptr;
  }
  void add_to(InputEffects& ie, const EffectSpec& e, const Model& model) const override {
    double& l = ie.limit[spec_input(e, model)];
    l = std::min(l, e.get("limit"));
  }
};

class GainType final : public EffectType {
 public:
  std::string name() const override { return "input_gain"; }
  std::vector<EffectParameter> parameters() const override {
    return {{"gain", "-", true, 1, EffectParameter::Range::positive}};
  }
  bool on_input_signal() const override { return true; }
  std::unique_ptr<Effect> bind(const EffectSpec&, const Model&, int) const override {
    return nullptr;
  }
  void add_to(InputEffects& ie, const EffectSpec& e, const Model& model) const override {
    ie.gain[spec_input(e, model)] *= e.get("gain");
  }
};

/// Column k of u read at t + shift (linear, end values held).
Vec shifted(const Vec& t, const Mat& u, int k, double shift) {
  SampledSignal sig(t, u.col(k), Interpolation::linear);
  Vec out(t.size());
  for (Eigen::Index i = 0; i < t.size(); ++i) sig.eval(t(i) + shift, &out(i));
  return out;
}

}  // namespace

const EffectType& input_delay_type() {
  static const DelayType t;
  return t;
}
const EffectType& actuator_saturation_type() {
  static const SaturationType t;
  return t;
}
const EffectType& input_gain_type() {
  static const GainType t;
  return t;
}

bool InputEffects::empty() const {
  for (double d : delay)
    if (d != 0) return false;
  for (double l : limit)
    if (std::isfinite(l)) return false;
  for (double g : gain)
    if (g != 1) return false;
  return true;
}

Mat InputEffects::apply(const Vec& t, const Mat& u) const {
  Mat out = u;
  for (int k = 0; k < u.cols(); ++k) {
    if (k < static_cast<int>(delay.size()) && delay[k] != 0)
      out.col(k) = shifted(t, u, k, -delay[k]);
    if (k < static_cast<int>(limit.size()) && std::isfinite(limit[k]))
      out.col(k) = out.col(k).cwiseMax(-limit[k]).cwiseMin(limit[k]);
    if (k < static_cast<int>(gain.size()) && gain[k] != 1) out.col(k) *= gain[k];
  }
  return out;
}

Mat InputEffects::invert(const Vec& t, const Mat& u, const std::vector<std::string>& names) const {
  Mat out = u;
  for (int k = 0; k < u.cols(); ++k) {
    if (k < static_cast<int>(gain.size()) && gain[k] != 1) out.col(k) /= gain[k];
    if (k < static_cast<int>(limit.size()) && std::isfinite(limit[k])) {
      Eigen::Index i;
      double peak = out.col(k).cwiseAbs().maxCoeff(&i);
      if (peak > limit[k])
        throw InfeasibleError("input " + names.at(k) + " needs " + num_text(out(i, k)) +
                              " at t = " + num_text(t(i)) +
                              " s, beyond its actuator_saturation limit ±" + num_text(limit[k]) +
                              ": slow the path down or raise the limit");
    }
    if (k < static_cast<int>(delay.size()) && delay[k] != 0)
      out.col(k) = shifted(t, Mat(out), k, delay[k]);
  }
  return out;
}

InputEffects input_effects(const std::vector<EffectSpec>& effects, const Model& model) {
  InputEffects ie;
  ie.delay.assign(model.nu(), 0.0);
  ie.limit.assign(model.nu(), std::numeric_limits<double>::infinity());
  ie.gain.assign(model.nu(), 1.0);
  for (const auto& e : effects)
    if (const EffectType* type = find_effect_type(e.type); type && type->on_input_signal())
      type->add_to(ie, e, model);
  return ie;
}

}  // namespace flexinv
