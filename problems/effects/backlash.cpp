// backlash: one more coordinate, the motor angle θ_m with inertia J_motor, on the other side of a
// gear gap of total width w: J_m θ̈_m = u − τ_g, and the joint gets τ_g = k·dz(θ_m − θ) +
// c·gate·(θ̇_m − θ̇), dz the dead zone of half-width w/2 (smoothed over 2 % of it), gate its
// slope; the base model's inertia at the joint is then the link side only. Contact: stiffness
// (default J_motor·(2π·200 Hz)²) and damping (default half-critical).
#include <cmath>

#include "problems/effects/effect.hpp"

namespace flexinv {

namespace {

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

class Gap : public EffectT<Gap> {
 public:
  Gap(const EffectSpec& e, const Model& base, int first)
      : input_(spec_input(e, base)),
        coord_(actuated_coordinate(base, input_)),
        motor_(first),
        b_(0.5 * e.get("width")),
        Jm_(e.get("J_motor")),
        k_(e.get("stiffness")),
        c_(e.get("damping")),
        eps_(0.02 * b_),
        name_(e.input),
        unit_(base.coordinate_units()[coord_]) {}
  std::vector<Coordinate> coordinates() const override { return {{"backlash_" + name_, unit_}}; }
  bool linear() const override { return false; }
  // The gear torque: the dead zone with rounded flanks, and its slope gating the damping.
  template <class S>
  void actuate_t(const S* q, const S* v, const S*, S* ub) const {
    const S d = q[motor_] - q[coord_], w = v[motor_] - v[coord_];
    const S dz = rounded_ramp(S(d - b_), eps_) - rounded_ramp(S(-d - b_), eps_);
    const S gate = rounded_step(S(d - b_), eps_) + rounded_step(S(-d - b_), eps_);
    ub[input_] = k_ * dz + c_ * gate * w;
  }
  template <class S>
  void residual_t(const S*, const S*, const S* a, const S* u, const S* ub, S* r) const {
    r[motor_] = Jm_ * a[motor_] + ub[input_] - u[input_];
  }
  void add_mass(Mat& M) const override { M(motor_, motor_) = Jm_; }
  double kinetic_energy(const Vec&, const Vec& v) const override {
    return 0.5 * Jm_ * v(motor_) * v(motor_);
  }
  double elastic_energy(const Vec& q) const override {
    const double d = q(motor_) - q(coord_), dz = std::abs(d) > b_ ? d - std::copysign(b_, d) : 0.0;
    return 0.5 * k_ * dz * dz;
  }
  void embed_rigid(Mat& T) const override { T.row(motor_) = T.row(coord_); }  // gap closed
  void initial_state(Vec& q0, Vec& v0) const override {  // in the middle of the gap
    q0(motor_) = q0(coord_);
    v0(motor_) = v0(coord_);
  }
  std::optional<ActuatorState> actuator_state() const override {
    return ActuatorState{ActuatorState::motor, name_, motor_, coord_, b_, Jm_};
  }

 private:
  int input_, coord_, motor_;
  double b_, Jm_, k_, c_, eps_;
  std::string name_, unit_;
};

class GapType final : public EffectType {
 public:
  std::string name() const override { return "backlash"; }
  std::vector<EffectParameter> parameters() const override {
    using R = EffectParameter::Range;
    return {{"width", "rad", true, 0, R::positive},
            {"J_motor", "kg m^2", true, 0, R::positive},
            {"stiffness", "N m/rad", false, -1, R::positive},
            {"damping", "N m s/rad", false, -1, R::positive}};
  }
  std::vector<EffectPropertyReason> properties() const override {
    return {{EffectProperty::no_unique_inverse,
             "has no unique inverse inside the gap (the joint does not depend on the motor "
             "there)"},
            {EffectProperty::nonlinear, "is nonlinear: contact at the flanks of the gap"}};
  }
  bool owns_actuator() const override { return true; }
  void complete(EffectSpec& e, const Model&, const EffectFail&) const override {
    // A stiff contact by default: 200 Hz against the motor inertia, half-critically damped.
    if (e.get("stiffness") < 0) e.set("stiffness", e.get("J_motor") * std::pow(2 * M_PI * 200, 2));
    if (e.get("damping") < 0) e.set("damping", std::sqrt(e.get("stiffness") * e.get("J_motor")));
  }
  std::unique_ptr<Effect> bind(const EffectSpec& e, const Model& base, int first) const override {
    return bind_component<Gap>(e, base, first);
  }
  int stage() const override { return 0; }
};

}  // namespace

const EffectType& backlash_type() {
  static const GapType t;
  return t;
}

}  // namespace flexinv
