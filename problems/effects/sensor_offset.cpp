// sensor_offset: y_s += offset.
#include "problems/effects/effect.hpp"

namespace flexinv {

namespace {

class Offset : public EffectT<Offset> {
 public:
  Offset(const EffectSpec& e, const Model& base, int)
      : sensor_(base.sensor_index(e.sensor)), offset_(e.get("offset")) {}
  template <class S>
  void outputs_t(const S*, const S*, const S*, S* y) const {
    y[sensor_] += offset_;
  }

 private:
  int sensor_;
  double offset_;
};

class OffsetType final : public EffectType {
 public:
  std::string name() const override { return "sensor_offset"; }
  std::vector<EffectParameter> parameters() const override {
    return {{"offset", "sensor unit", true, 0, EffectParameter::Range::any}};
  }
  Target target() const override { return Target::sensor; }
  std::unique_ptr<Effect> bind(const EffectSpec& e, const Model& base, int first) const override {
    return bind_component<Offset>(e, base, first);
  }
  int stage() const override { return 5; }
};

}  // namespace

const EffectType& sensor_offset_type() {
  static const OffsetType t;
  return t;
}

}  // namespace flexinv
