// Sensor calibration: sensor_gain  y_s ← gain · y_s (a wrong scale factor of the sensor or its
// amplifier); sensor_offset  y_s += offset. The gain acts first (stage 5, the offset 6).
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

class Gain : public EffectT<Gain> {
 public:
  Gain(const EffectSpec& e, const Model& base, int)
      : sensor_(base.sensor_index(e.sensor)), gain_(e.get("gain")) {}
  template <class S>
  void outputs_t(const S*, const S*, const S*, S* y) const {
    y[sensor_] *= gain_;
  }

 private:
  int sensor_;
  double gain_;
};

class GainType final : public EffectType {
 public:
  std::string name() const override { return "sensor_gain"; }
  std::vector<EffectParameter> parameters() const override {
    return {{"gain", "-", true, 1, EffectParameter::Range::positive}};
  }
  Target target() const override { return Target::sensor; }
  std::unique_ptr<Effect> bind(const EffectSpec& e, const Model& base, int first) const override {
    return bind_component<Gain>(e, base, first);
  }
  int stage() const override { return 5; }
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
  int stage() const override { return 6; }
};

}  // namespace

const EffectType& sensor_gain_type() {
  static const GainType t;
  return t;
}

const EffectType& sensor_offset_type() {
  static const OffsetType t;
  return t;
}

}  // namespace flexinv
