// extra_mode: one coordinate more, a spectator mode η the base model lacks (a torsion mode seen by
// one strain gauge, seed 004):  η̈ + 2ζωη̇ + ω²η = g_u τ, τ the torque its input delivers to the
// base model; sensors y_s += g_s η. Only g_u·g_s is observable.
#include <cmath>
#include <set>

#include "problems/effects/effect.hpp"
#include "problems/yaml_field.hpp"

namespace flexinv {

namespace {

class ExtraMode : public EffectT<ExtraMode> {
 public:
  ExtraMode(const EffectSpec& e, const Model& base, int first)
      : input_(spec_input(e, base)),
        coord_(first),
        omega_(2 * M_PI * e.get("frequency")),
        zeta_(e.get("zeta")),
        gain_u_(e.get("input_gain")) {
    for (const auto& [s, g] : e.gains) gains_.emplace_back(base.sensor_index(s), g);
  }
  std::vector<Coordinate> coordinates() const override { return {{"extra_mode", "-", true}}; }
  template <class S>
  void residual_t(const S* q, const S* v, const S* a, const S*, const S* ub, S* r) const {
    r[coord_] = a[coord_] + 2.0 * zeta_ * omega_ * v[coord_] + omega_ * omega_ * q[coord_] -
                gain_u_ * ub[input_];
  }
  template <class S>
  void outputs_t(const S* q, const S*, const S*, S* y) const {
    for (const auto& [s, g] : gains_) y[s] += g * q[coord_];
  }
  void add_mass(Mat& M) const override { M(coord_, coord_) = 1.0; }
  double kinetic_energy(const Vec&, const Vec& v) const override {
    return 0.5 * v(coord_) * v(coord_);
  }
  double elastic_energy(const Vec& q) const override {
    return 0.5 * omega_ * omega_ * q(coord_) * q(coord_);
  }

 private:
  int input_, coord_;
  double omega_, zeta_, gain_u_;
  std::vector<std::pair<int, double>> gains_;
};

class ExtraModeType final : public EffectType {
 public:
  std::string name() const override { return "extra_mode"; }
  std::vector<EffectParameter> parameters() const override {
    using R = EffectParameter::Range;
    return {{"frequency", "Hz", true, 0, R::positive},
            {"zeta", "-", true, 0, R::unit_interval},
            {"input_gain", "1/(N m s^2)", false, 1.0, R::positive}};
  }
  std::vector<std::string> extra_keys() const override { return {"gains"}; }
  void parse_extra(const Field& f, EffectSpec& e, const Model& base) const override {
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
  void complete(EffectSpec& e, const Model& base, const EffectFail& fail) const override {
    if (e.gains.empty()) fail("gains", "extra_mode needs gains: {<sensor>: <gain>, ...}");
    for (const auto& [s, g] : e.gains)
      if (base.sensor_index(s) < 0 || !std::isfinite(g))
        fail("gains", "sensor '" + s + "': unknown, or its gain is not a finite number");
  }
  std::unique_ptr<Effect> bind(const EffectSpec& e, const Model& base, int first) const override {
    return bind_component<ExtraMode>(e, base, first);
  }
  int stage() const override { return 4; }
};

}  // namespace

const EffectType& extra_mode_type() {
  static const ExtraModeType t;
  return t;
}

}  // namespace flexinv
