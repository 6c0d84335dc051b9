// joint_pd: the input becomes the position command q_c of a joint PD controller around the
// motor (as a robot's joint position controllers take them, seed 002): the base model's input
// is the torque  u = k_p (q_c − q_M) − k_d q̇_M,  q_M = bᵀq the motor angle the input drives
// (b its column of B: the motor coordinate of an elastic joint, N θ of a geared rigid one). No
// coordinate of its own; the inversion methods then return motor-position commands directly,
// and a model with it, driven by those commands, is the closed loop the robot runs.
#include "problems/effects/effect.hpp"

namespace flexinv {

namespace {

class JointPd : public EffectT<JointPd> {
 public:
  JointPd(const EffectSpec& e, const Model& base, int)
      : input_(spec_input(e, base)), kp_(e.get("kp")), kd_(e.get("kd")) {
    const Vec b = input_column(base, input_);
    for (int j = 0; j < base.nq(); ++j)
      if (b[j] != 0) b_.emplace_back(j, b[j]);
    unit_ = base.coordinate_units()[static_cast<size_t>(b_.empty() ? 0 : b_.front().first)];
  }
  void input_units(std::vector<std::string>& units) const override { units[input_] = unit_; }
  template <class S>
  void actuate_t(const S* q, const S* v, const S* u, S* ub) const {
    S qm = S(0.0), vm = S(0.0);
    for (const auto& [j, b] : b_) {
      qm = qm + b * q[j];
      vm = vm + b * v[j];
    }
    ub[input_] = kp_ * (u[input_] - qm) - kd_ * vm;
  }

 private:
  int input_;
  double kp_, kd_;
  std::vector<std::pair<int, double>> b_;  // the motor angle's coefficients
  std::string unit_;
};

class JointPdType final : public EffectType {
 public:
  std::string name() const override { return "joint_pd"; }
  std::vector<EffectParameter> parameters() const override {
    using R = EffectParameter::Range;
    return {{"kp", "N m/rad", true, 0, R::positive}, {"kd", "N m s/rad", true, 0, R::non_negative}};
  }
  bool owns_actuator() const override { return true; }
  void complete(EffectSpec& e, const Model& base, const EffectFail& fail) const override {
    if (input_column(base, spec_input(e, base)).cwiseAbs().maxCoeff() == 0)
      fail("input", "this input drives no coordinate of the model");
  }
  std::unique_ptr<Effect> bind(const EffectSpec& e, const Model& base, int first) const override {
    return bind_component<JointPd>(e, base, first);
  }
  int stage() const override { return 0; }
};

}  // namespace

const EffectType& joint_pd_type() {
  static const JointPdType t;
  return t;
}

}  // namespace flexinv
