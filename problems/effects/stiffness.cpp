// amplitude_dependent_stiffness: the spring an input drives (Model::spring: a flexible link's
// beam, an elastic joint's spring) with force K q and deflection s = c q becomes
// (1 + κ s²) K q. Hardening κ > 0, softening κ < 0.
#include "problems/effects/effect.hpp"

namespace flexinv {

namespace {

class Stiffening : public EffectT<Stiffening> {
 public:
  Stiffening(const EffectSpec& e, const Model& base, int)
      : kappa_(e.get("kappa")), spring_(*base.spring(spec_input(e, base))) {}
  bool linear() const override { return false; }
  template <class S>
  void residual_t(const S* q, const S*, const S*, const S*, const S*, S* r) const {
    const std::vector<int>& c = spring_.coords;
    const int n = static_cast<int>(c.size());
    S s(0.0);
    for (int i = 0; i < n; ++i) s += spring_.amplitude(i) * q[c[i]];
    const S factor = kappa_ * s * s;
    for (int i = 0; i < n; ++i) {
      S f(0.0);
      for (int j = 0; j < n; ++j) f += spring_.K(i, j) * q[c[j]];
      r[c[i]] += factor * f;
    }
  }
  // The work of the added force along the straight path from rest: ∫₀¹ κ (λs)² K (λq)·q dλ
  // = ¼ κ s² qᵀK q (exact potential where the force is a gradient, as for a joint spring).
  double elastic_energy(const Vec& q) const override {
    const int n = static_cast<int>(spring_.coords.size());
    Vec x(n);
    for (int i = 0; i < n; ++i) x(i) = q(spring_.coords[i]);
    const double s = spring_.amplitude.dot(x);
    return 0.25 * kappa_ * s * s * x.dot(spring_.K * x);
  }

 private:
  double kappa_;
  Spring spring_;
};

class StiffeningType final : public EffectType {
 public:
  std::string name() const override { return "amplitude_dependent_stiffness"; }
  std::vector<EffectParameter> parameters() const override {
    return {{"kappa", "1/m^2 or 1/rad^2", true, 0, EffectParameter::Range::any}};
  }
  Target target() const override { return Target::spring; }
  std::vector<EffectPropertyReason> properties() const override {
    return {{EffectProperty::nonlinear,
             "is nonlinear: a stiffness that changes the modes' balance with the amplitude"}};
  }
  void complete(EffectSpec& e, const Model& base, const EffectFail& fail) const override {
    const int k = spec_input(e, base);
    if (!base.spring(k))
      fail(e.input.empty() ? "" : "input",
           "amplitude_dependent_stiffness needs a spring between the actuator and what it "
           "drives (an elastic joint, a flexible link's beam); input " +
               base.inputs()[k] + " drives none");
  }
  std::unique_ptr<Effect> bind(const EffectSpec& e, const Model& base, int first) const override {
    return bind_component<Stiffening>(e, base, first);
  }
  int stage() const override { return 2; }
};

}  // namespace

const EffectType& amplitude_dependent_stiffness_type() {
  static const StiffeningType t;
  return t;
}

}  // namespace flexinv
