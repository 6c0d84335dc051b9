// coulomb_friction (a smooth Karnopp law) and viscous_friction on the coordinate an input drives.
#include <cmath>

#include "problems/effects/effect.hpp"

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

class Friction : public EffectT<Friction> {
 public:
  Friction(const EffectSpec& e, const Model& base, int)
      : coord_(actuated_coordinate(base, spec_input(e, base))) {
    if (e.type == "coulomb_friction") {
      coulomb_ = true;
      tau_c_ = e.get("tau_c");
      tau_s_ = e.get("tau_s");
      dv_ = e.get("dv");
    } else {
      b_ = e.get("b");
    }
  }
  bool linear() const override { return !coulomb_; }
  template <class S>
  void residual_t(const S*, const S* v, const S*, const S*, const S*, S* r) const {
    const S& w = v[coord_];
    if (b_ != 0) r[coord_] += b_ * w;
    if (tau_c_ != 0 || tau_s_ != 0) r[coord_] += friction_law(w, tau_c_, tau_s_, dv_);
  }

 private:
  int coord_;
  bool coulomb_ = false;
  double tau_c_ = 0, tau_s_ = 0, dv_ = 1, b_ = 0;
};

class CoulombType final : public EffectType {
 public:
  std::string name() const override { return "coulomb_friction"; }
  std::vector<EffectParameter> parameters() const override {
    using R = EffectParameter::Range;
    return {{"tau_c", "N m", true, 0, R::non_negative},
            {"tau_s", "N m", false, -1, R::non_negative},
            {"dv", "rad/s", false, 0.01, R::positive}};
  }
  std::vector<EffectPropertyReason> properties() const override {
    return {{EffectProperty::nonlinear, "is nonlinear: a friction law steep at zero speed"}};
  }
  void complete(EffectSpec& e, const Model&, const EffectFail&) const override {
    if (e.get("tau_s") < 0) e.set("tau_s", e.get("tau_c"));  // no breakaway peak
  }
  std::unique_ptr<Effect> bind(const EffectSpec& e, const Model& base, int first) const override {
    return bind_component<Friction>(e, base, first);
  }
};

class ViscousType final : public EffectType {
 public:
  std::string name() const override { return "viscous_friction"; }
  std::vector<EffectParameter> parameters() const override {
    return {{"b", "N m s/rad", true, 0, EffectParameter::Range::non_negative}};
  }
  std::unique_ptr<Effect> bind(const EffectSpec& e, const Model& base, int first) const override {
    return bind_component<Friction>(e, base, first);
  }
};

}  // namespace

const EffectType& coulomb_friction_type() {
  static const CoulombType t;
  return t;
}
const EffectType& viscous_friction_type() {
  static const ViscousType t;
  return t;
}

double CoulombFriction::smooth(double w) const { return friction_law(w, tau_c, tau_s, dv); }

std::vector<CoulombFriction> coulomb_frictions(const Model& model) {
  std::vector<CoulombFriction> out;
  const Model* base = &bare_model(model);
  for (const auto& e : model.effect_list())
    if (e.type == coulomb_friction_type().name())
      out.push_back({actuated_coordinate(*base, spec_input(e, *base)), e.get("tau_c"),
                     e.get("tau_s"), e.get("dv")});
  return out;
}

}  // namespace flexinv
