// The serial arm's physical parameters (what the diagnosis fits) and its joint springs.
#include <limits>

#include "problems/effects.hpp"
#include "problems/errors.hpp"
#include "problems/serial_arm.hpp"

namespace flexinv {

namespace {

using K = ModelParameter::Kind;

// The field of p a parameter name refers to (null if none).
double* arm_field(SerialArmParams& p, const std::string& name) {
  for (size_t i = 0; i < p.joints.size(); ++i) {
    const std::string j = "joints[" + std::to_string(i) + "].";
    ArmJoint& J = p.joints[i];
    if (name == j + "stiffness") return &J.stiffness;
    if (name == j + "damping") return &J.damping;
    if (name == j + "motor_inertia") return &J.motor_inertia;
    if (name == j + "motor_viscous") return &J.motor_viscous;
    if (name == j + "gear_ratio") return &J.gear_ratio;
    if (name == j + "mass") return &J.mass;
  }
  for (size_t i = 0; i < p.links.size(); ++i) {
    const std::string l = "links[" + std::to_string(i) + "].";
    ArmLink& L = p.links[i];
    if (name == l + "mass") return &L.mass;
    if (name == l + "inertia") return &L.inertia;
    if (name == l + "E") return &L.beam.E;
    if (name == l + "rho") return &L.beam.rho;
    if (name == l + "zeta") return &L.zeta;
  }
  if (name == "payload.mass") return &p.payload_mass;
  if (name == "payload.inertia") return &p.payload_inertia;
  return nullptr;
}

}  // namespace

std::vector<ModelParameter> SerialArm::parameters() const {
  std::vector<ModelParameter> out;
  for (size_t i = 0; i < p_.joints.size(); ++i) {
    const std::string j = "joints[" + std::to_string(i) + "].";
    const ArmJoint& J = p_.joints[i];
    if (J.elastic) {
      out.push_back(
          physical_parameter(j + "stiffness", "N m/rad", J.stiffness, true, K::stiffness, true));
      out.push_back(
          physical_parameter(j + "damping", "N m s/rad", J.damping, false, K::damping, true));
    }
    out.push_back(physical_parameter(j + "motor_inertia", "kg m^2", J.motor_inertia, J.elastic,
                                     K::inertia, true));
    out.push_back(physical_parameter(j + "motor_viscous", "N m s/rad", J.motor_viscous, false,
                                     K::damping, false));
    out.push_back(
        physical_parameter(j + "gear_ratio", "-", J.gear_ratio, true, K::geometry, false));
    out.push_back(physical_parameter(j + "mass", "kg", J.mass, false, K::mass, true));
  }
  for (size_t i = 0; i < p_.links.size(); ++i) {
    const std::string l = "links[" + std::to_string(i) + "].";
    if (p_.links[i].flexible) {
      // A flexible link's beam: its modulus, mass per length and damping ratio.
      const ArmLink& L = p_.links[i];
      for (const ModelParameter& m : beam_parameters(
               l, "links[" + std::to_string(i) + "].flexible.", L.beam.E, L.beam.rho, L.zeta))
        out.push_back(m);
      continue;
    }
    out.push_back(physical_parameter(l + "mass", "kg", p_.links[i].mass, true, K::mass, true));
    out.push_back(
        physical_parameter(l + "inertia", "kg m^2", p_.links[i].inertia, false, K::inertia, true));
  }
  out.push_back(physical_parameter("payload.mass", "kg", p_.payload_mass, false, K::mass, false));
  out.push_back(physical_parameter("payload.inertia", "kg m^2", p_.payload_inertia, false,
                                   K::inertia, false));
  return out;
}

std::shared_ptr<Model> SerialArm::with_parameters(
    const std::vector<std::pair<std::string, double>>& values) const {
  SerialArmParams p = p_;
  const std::vector<ModelParameter> list = parameters();
  for (const auto& [name, x] : values) {
    checked_parameter(*this, list, name, x);
    *arm_field(p, name) = x;
  }
  return with_effects(std::make_shared<SerialArm>(p), effect_list());
}

std::optional<Spring> SerialArm::spring(int input) const {
  // Input k is the motor torque of joint k: its spring k d on d = θ_m/G − θ, i.e. the force
  // K q with K = k c cᵀ, c = (1/G, −1) on (θ_m, θ).
  if (input < 0 || input >= links() || motor_index(input) < 0) return std::nullopt;
  const ArmJoint& J = p_.joints[static_cast<size_t>(input)];
  Spring s;
  s.what = "the spring of joint " + std::to_string(input + 1);
  s.coords = {motor_index(input), theta_index(input)};
  s.amplitude = Eigen::RowVector2d(1.0 / J.gear_ratio, -1.0);
  s.K = J.stiffness * s.amplitude.transpose() * s.amplitude;
  return s;
}

}  // namespace flexinv
