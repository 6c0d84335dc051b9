// motor_electrical: the input becomes the armature voltage V; one coordinate more, the charge q_c,
// whose rate is the current i:  L di/dt + R i + k_e ω_M = V, and the base model's input — the
// torque on the motor — is k_t i. ω_M = bᵀv is the motor's speed, the velocity the input's torque
// does its work on (b the input's column of B: the motor coordinate of an elastic joint, N θ of a
// geared rigid one, the hub of a flexible link), so that with k_t = k_e the back-EMF takes from
// the circuit exactly the power the torque gives the mechanics (a datasheet's motor constants).
#include "problems/effects/effect.hpp"

namespace flexinv {

namespace {

class Electric : public EffectT<Electric> {
 public:
  Electric(const EffectSpec& e, const Model& base, int first)
      : input_(spec_input(e, base)),
        coord_(actuated_coordinate(base, input_)),
        charge_(first),
        R_(e.get("R")),
        L_(e.get("L")),
        k_t_(e.get("k_t")),
        k_e_(e.get("k_e")),
        name_(e.input) {
    const Vec b = input_column(base, input_);
    for (int j = 0; j < base.nq(); ++j)
      if (b[j] != 0) b_.emplace_back(j, b[j]);
  }
  std::vector<Coordinate> coordinates() const override { return {{"charge_" + name_, "C"}}; }
  void input_units(std::vector<std::string>& units) const override { units[input_] = "V"; }
  template <class S>
  void actuate_t(const S*, const S* v, const S*, S* ub) const {
    ub[input_] = k_t_ * v[charge_];
  }
  template <class S>
  void residual_t(const S*, const S* v, const S* a, const S* u, const S*, S* r) const {
    S omega = S(0.0);  // the motor's speed
    for (const auto& [j, b] : b_) omega = omega + b * v[j];
    r[charge_] = L_ * a[charge_] + R_ * v[charge_] + k_e_ * omega - u[input_];
  }
  void add_mass(Mat& M) const override { M(charge_, charge_) = L_; }
  double kinetic_energy(const Vec&, const Vec& v) const override {
    return 0.5 * L_ * v(charge_) * v(charge_);
  }
  std::optional<ActuatorState> actuator_state() const override {
    return ActuatorState{ActuatorState::charge, name_, charge_, coord_};
  }

 private:
  int input_, coord_, charge_;  // (coord_: the coordinate it drives, for the diagnosis)
  double R_, L_, k_t_, k_e_;
  std::string name_;
  std::vector<std::pair<int, double>> b_;  // the motor speed's coefficients
};

class ElectricType final : public EffectType {
 public:
  std::string name() const override { return "motor_electrical"; }
  std::vector<EffectParameter> parameters() const override {
    using R = EffectParameter::Range;
    return {{"R", "Ohm", true, 0, R::positive},
            {"L", "H", true, 0, R::positive},
            {"k_t", "N m/A", true, 0, R::positive},
            {"k_e", "V s/rad", true, 0, R::non_negative}};
  }
  std::vector<EffectPropertyReason> properties() const override {
    return {{EffectProperty::actuator_dynamics,
             "puts armature dynamics between the input and the joint"},
            {EffectProperty::integrating_state,
             "adds the armature charge, a coordinate that only enters through its rate (the "
             "current)"}};
  }
  bool owns_actuator() const override { return true; }
  std::unique_ptr<Effect> bind(const EffectSpec& e, const Model& base, int first) const override {
    return bind_component<Electric>(e, base, first);
  }
  int stage() const override { return 3; }
};

}  // namespace

const EffectType& motor_electrical_type() {
  static const ElectricType t;
  return t;
}

}  // namespace flexinv
