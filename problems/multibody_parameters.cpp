// The planar multibody model's physical parameters (what the diagnosis fits): every rigid
// body's mass and inertia, every beam's modulus, mass per length and damping ratio, every
// joint's viscous damping. Named by body and joint (bodies[long].E), found in the file by index.
#include "problems/effects.hpp"
#include "problems/multibody.hpp"

namespace flexinv {

namespace {

using K = ModelParameter::Kind;

// The field of p a parameter name refers to (null if none).
double* multibody_field(PlanarMultibodyParams& p, const std::string& name) {
  for (MbBody& B : p.bodies) {
    const std::string b = "bodies[" + B.name + "].";
    if (B.beam) {
      if (name == b + "E") return &B.props.E;
      if (name == b + "rho") return &B.props.rho;
      if (name == b + "zeta") return &B.zeta;
    } else {
      if (name == b + "mass") return &B.mass;
      if (name == b + "inertia") return &B.inertia;
    }
  }
  for (MbJoint& J : p.joints)
    if (name == "joints[" + J.name + "].damping") return &J.damping;
  return nullptr;
}

}  // namespace

std::vector<ModelParameter> PlanarMultibody::parameters() const {
  std::vector<ModelParameter> out;
  for (size_t i = 0; i < p_.bodies.size(); ++i) {
    const MbBody& B = p_.bodies[i];
    const std::string name = "bodies[" + B.name + "].", path = "bodies[" + std::to_string(i) + "].";
    if (B.beam) {
      for (const ModelParameter& m :
           beam_parameters(name, path + "beam.", B.props.E, B.props.rho, B.zeta))
        out.push_back(m);
      continue;
    }
    // A body an active joint carries from the ground (a carriage, a hub) is on the actuator's
    // side of that input.
    const int j = parent_joint_[i];
    const MbJoint& J = p_.joints[static_cast<size_t>(j)];
    int input = -1;
    if (J.active && J.at.body < 0) {
      input = 0;
      for (int k = 0; k < j; ++k) input += p_.joints[static_cast<size_t>(k)].active ? 1 : 0;
    }
    for (auto [what, unit, value, kind] :
         {std::tuple<const char*, const char*, double, K>{"mass", "kg", B.mass, K::mass},
          {"inertia", "kg m^2", B.inertia, K::inertia}}) {
      ModelParameter m = physical_parameter(name + what, unit, value, false, kind, true);
      m.path = path + what;
      m.actuator_input = input;
      out.push_back(m);
    }
  }
  for (const MbJoint& J : p_.joints) {
    if (J.type == MbJoint::Type::fixed) continue;
    ModelParameter m =
        physical_parameter("joints[" + J.name + "].damping",
                           J.type == MbJoint::Type::prismatic ? "N s/m" : "N m s/rad", J.damping,
                           false, K::damping, true);
    m.path = "joints[" + std::to_string(J.source) + "].damping";
    out.push_back(m);
  }
  return out;
}

std::shared_ptr<Model> PlanarMultibody::with_parameters(
    const std::vector<std::pair<std::string, double>>& values) const {
  PlanarMultibodyParams p = p_;
  const std::vector<ModelParameter> list = parameters();
  for (const auto& [name, x] : values) {
    checked_parameter(*this, list, name, x);
    *multibody_field(p, name) = x;
  }
  return with_effects(std::make_shared<PlanarMultibody>(p), effect_list());
}

std::shared_ptr<const Model> PlanarMultibody::with_sensors(const std::vector<int>& keep) const {
  PlanarMultibodyParams p = p_;
  p.sensors.clear();
  p.sensor_points.clear();
  p.deflection_scale.clear();
  for (int i : keep) {
    const size_t k = static_cast<size_t>(i);
    p.sensors.push_back(p_.sensors.at(k));
    // (Both lists may be shorter than the sensors': their defaults fill the rest.)
    p.sensor_points.push_back(k < p_.sensor_points.size() ? p_.sensor_points[k] : MbPoint{});
    p.deflection_scale.push_back(k < p_.deflection_scale.size() ? p_.deflection_scale[k] : 1.0);
  }
  return std::make_shared<PlanarMultibody>(p);
}

}  // namespace flexinv
