#include "problems/model_io.hpp"

#include <algorithm>
#include <set>

#include "problems/effects.hpp"
#include "problems/errors.hpp"
#include "problems/flexible_link.hpp"
#include "problems/multibody.hpp"
#include "problems/serial_arm.hpp"
#include "problems/spring_chain.hpp"
#include "problems/text.hpp"
#include "problems/urdf_io.hpp"

namespace flexinv {

const std::vector<std::string>& model_types() {
  static const std::vector<std::string> t = {"flexible_link", "serial_arm", "spring_chain",
                                             "planar_multibody", "spatial_arm"};
  return t;
}

namespace {

// The beam's finite elements (`elements:`, default `fallback`): enough to resolve the modes, and
// few enough for the dense FE eigenproblem (matrices of (2e + 2)² entries, time ∝ e³; the modes
// converge long before the limit).
constexpr int kMaxBeamElements = 500;
int beam_elements(const Field& f, int modes, int fallback) {
  if (!f.has("elements")) return fallback;
  const Field e = f["elements"];
  const int n = e.integer_at_least(1);
  if (n < 2 * modes + 2)
    e.fail("too few beam elements to resolve " + std::to_string(modes) + " modes: need at least " +
           std::to_string(2 * modes + 2));
  if (n > kMaxBeamElements)
    e.fail("at most " + std::to_string(kMaxBeamElements) +
           " beam elements are supported (the dense FE eigenproblem grows with the cube; " +
           std::to_string(fallback) + ", the default for " + std::to_string(modes) +
           " modes, resolves them)");
  return n;
}

// A flexible beam's E, I, rho, modes (1..30), elements (default max(min_elements, 4 modes)),
// zeta and h; the caller sets the length and the allowed keys.
void parse_beam(const Field& b, int min_elements, BeamProperties& beam, int& modes, double& zeta,
                double& h) {
  beam.E = b.required("E").positive("Pa");
  beam.I = b.required("I").positive("m^4");
  beam.rho = b.required("rho").positive("kg/m");
  modes = b.required("modes").integer_at_least(1);
  if (modes > 30) b["modes"].fail("at most 30 flexible modes are supported");
  beam.elements = beam_elements(b, modes, std::max(min_elements, 4 * modes));
  zeta = b.has("zeta") ? b["zeta"].in_range(0.0, 1.0, "-") : 0.0;
  h = b.non_negative_or("h", 0.0, "m");
}

// A sensor entry: name, kind, and the kind-specific fields allowed by `extra`.
Sensor parse_sensor(const Field& f, const std::vector<std::string>& kinds,
                    std::set<std::string>& seen) {
  Sensor s;
  s.name = f.required("name").text();
  if (s.name.empty() || s.name == "t") f["name"].fail("sensor names must be non-empty and not 't'");
  if (!seen.insert(s.name).second) f["name"].fail("duplicate sensor name");
  s.kind = f.required("kind").one_of(kinds);
  return s;
}

std::vector<std::string> parse_inputs(const Field& root, size_t count,
                                      const std::vector<std::string>& defaults) {
  if (!root.has("inputs")) return defaults;
  std::vector<std::string> in = root["inputs"].texts();
  if (in.size() != count)
    root["inputs"].fail("expected " + std::to_string(count) + " input name(s), one per actuator");
  std::set<std::string> seen;
  for (const auto& s : in)
    if (s.empty() || s == "t" || !seen.insert(s).second)
      root["inputs"].fail("input names must be unique, non-empty and not 't'");
  return in;
}

std::shared_ptr<Model> load_flexible_link(const Field& root) {
  root.only_keys(
      {"name", "type", "parameters", "modes", "elements", "inputs", "sensors", "effects", "notes"});
  FlexibleLinkParams p;
  p.name = root.has("name") ? root["name"].text() : "flexible_link";
  Field par = root.required("parameters");
  par.only_keys({"E", "I", "rho", "L", "J_hub", "m_tip", "J_tip", "zeta", "h"});
  p.beam.E = par.required("E").positive("Pa");
  p.beam.I = par.required("I").positive("m^4");
  p.beam.rho = par.required("rho").positive("kg/m");
  p.beam.L = par.required("L").positive("m");
  p.J_hub = par.required("J_hub").non_negative("kg m^2");
  p.m_tip = par.non_negative_or("m_tip", 0.0, "kg");
  p.J_tip = par.non_negative_or("J_tip", 0.0, "kg m^2");
  p.zeta = par.has("zeta") ? par["zeta"].in_range(0.0, 1.0, "-") : 0.0;
  p.h = par.non_negative_or("h", 0.0, "m");
  p.modes = root.required("modes").integer_at_least(1);
  if (p.modes > 30) root["modes"].fail("at most 30 flexible modes are supported");
  p.beam.elements = beam_elements(root, p.modes, std::max(24, 4 * p.modes));
  p.input = parse_inputs(root, 1, {"tau"})[0];
  const std::vector<std::string> kinds = {"hub_angle", "hub_velocity", "tip_deflection",
                                          "tip_angle", "strain",       "tip_acceleration"};
  std::set<std::string> seen;
  if (root.has("sensors")) {
    for (const Field& f : root["sensors"].items()) {
      Sensor s = parse_sensor(f, kinds, seen);
      if (s.kind == "strain") {
        f.only_keys({"name", "kind", "x"});
        s.x = f.required("x").in_range(0.0, p.beam.L, "m");
        if (!(p.h > 0))
          f["kind"].fail("a strain sensor needs parameters.h (beam thickness [m]) > 0");
      } else {
        f.only_keys({"name", "kind"});
      }
      p.sensors.push_back(s);
    }
  }
  return std::make_shared<FlexibleLink>(p);
}

std::shared_ptr<Model> load_serial_arm(const Field& root) {
  root.only_keys({"name", "type", "gravity", "links", "joints", "payload", "inputs", "sensors",
                  "initial", "effects", "notes"});
  SerialArmParams p;
  p.name = root.has("name") ? root["name"].text() : "serial_arm";
  p.gravity = root.has("gravity") ? root["gravity"].non_negative("m/s^2") : 0.0;
  std::vector<Field> links = root.required("links").items();
  std::vector<Field> joints = root.required("joints").items();
  if (links.empty()) root["links"].fail("at least one link is required");
  if (joints.size() != links.size())
    root["joints"].fail("expected one joint per link (" + std::to_string(links.size()) + ")");
  for (const Field& f : links) {
    ArmLink L;
    L.length = f.required("length").positive("m");
    if (f.has("flexible")) {
      f.only_keys({"length", "flexible"});
      Field b = f["flexible"];
      b.only_keys({"E", "I", "rho", "modes", "zeta", "h", "elements"});
      L.flexible = true;
      L.beam.L = L.length;
      parse_beam(b, 16, L.beam, L.modes, L.zeta, L.h);
    } else {
      f.only_keys({"length", "mass", "com", "inertia"});
      L.mass = f.required("mass").positive("kg");
      L.com = f.has("com") ? f["com"].in_range(0.0, L.length, "m") : 0.5 * L.length;
      L.inertia = f.non_negative_or("inertia", L.mass * L.length * L.length / 12.0, "kg m^2");
    }
    p.links.push_back(L);
  }
  for (const Field& f : joints) {
    ArmJoint J;
    std::string type = f.required("type").one_of({"rigid", "elastic"});
    J.elastic = type == "elastic";
    if (J.elastic) {
      f.only_keys(
          {"type", "stiffness", "damping", "motor_inertia", "motor_viscous", "gear_ratio", "mass"});
      J.stiffness = f.required("stiffness").positive("N m/rad");
      J.damping = f.non_negative_or("damping", 0.0, "N m s/rad");
      J.motor_inertia = f.required("motor_inertia").positive("kg m^2");
    } else {
      f.only_keys({"type", "motor_inertia", "motor_viscous", "gear_ratio", "mass"});
      J.motor_inertia = f.non_negative_or("motor_inertia", 0.0, "kg m^2");
    }
    J.motor_viscous = f.non_negative_or("motor_viscous", 0.0, "N m s/rad");
    J.gear_ratio = f.positive_or("gear_ratio", 1.0, "-");
    J.mass = f.non_negative_or("mass", 0.0, "kg");
    p.joints.push_back(J);
  }
  int ncoord = 0;
  for (size_t i = 0; i < p.links.size(); ++i)
    ncoord += 1 + (p.joints[i].elastic ? 1 : 0) + (p.links[i].flexible ? p.links[i].modes : 0);
  if (ncoord > kMaxCoordinates)
    root["links"].fail("the arm would have " + std::to_string(ncoord) + " coordinates; at most " +
                       std::to_string(kMaxCoordinates) + " are supported (fewer links or modes)");
  if (root.has("payload")) {
    Field pl = root["payload"];
    pl.only_keys({"mass", "inertia"});
    p.payload_mass = pl.non_negative_or("mass", 0.0, "kg");
    p.payload_inertia = pl.non_negative_or("inertia", 0.0, "kg m^2");
  }
  std::vector<std::string> def;
  for (size_t i = 1; i <= links.size(); ++i) def.push_back("tau" + std::to_string(i));
  p.inputs = parse_inputs(root, links.size(), def);
  const std::vector<std::string> kinds = {
      "joint_angle", "joint_velocity", "motor_angle", "motor_velocity",  "spring_torque",
      "tip_x",       "tip_y",          "tip_angle",   "link_deflection", "strain"};
  std::set<std::string> seen;
  const int n = static_cast<int>(links.size());
  if (root.has("sensors")) {
    for (const Field& f : root["sensors"].items()) {
      Sensor s = parse_sensor(f, kinds, seen);
      const std::string& k = s.kind;
      if (k == "tip_x" || k == "tip_y" || k == "tip_angle") {
        f.only_keys({"name", "kind"});
      } else if (k == "link_deflection" || k == "strain") {
        f.only_keys(k == "strain" ? std::set<std::string>{"name", "kind", "link", "x"}
                                  : std::set<std::string>{"name", "kind", "link"});
        Field lf = f.required("link");
        s.index = lf.integer_at_least(1) - 1;
        if (s.index >= n) lf.fail("there are only " + std::to_string(n) + " links");
        if (!p.links[s.index].flexible)
          lf.fail("this link is rigid; the sensor needs a flexible one");
        if (k == "strain") {
          s.x = f.required("x").in_range(0.0, p.links[s.index].length, "m");
          if (!(p.links[s.index].h > 0))
            f["kind"].fail("a strain sensor needs the link's flexible.h (thickness [m]) > 0");
        }
      } else {
        f.only_keys({"name", "kind", "joint"});
        Field jf = f.required("joint");
        s.index = jf.integer_at_least(1) - 1;
        if (s.index >= n) jf.fail("there are only " + std::to_string(n) + " joints");
        if ((k == "motor_angle" || k == "motor_velocity" || k == "spring_torque") &&
            !p.joints[s.index].elastic)
          jf.fail("this joint is rigid; " + k + " needs an elastic joint");
      }
      p.sensors.push_back(s);
    }
  }
  if (root.has("initial")) {
    Field ini = root["initial"];
    if (!ini.is_map()) ini.fail("expected a map coordinate: value, e.g. {theta1: 0.2}");
    // Coordinate names depend on the structure: build once without initial values to know them.
    SerialArm probe(p);
    std::set<std::string> names(probe.coordinates().begin(), probe.coordinates().end());
    ini.only_keys(names);
    for (const std::string& c : probe.coordinates())
      if (ini.has(c)) p.initial.emplace_back(c, ini[c].number());
  }
  return std::make_shared<SerialArm>(p);
}

std::shared_ptr<Model> load_spring_chain(const Field& root) {
  root.only_keys(
      {"name", "type", "masses", "springs", "dampers", "inputs", "sensors", "effects", "notes"});
  SpringChainParams p;
  p.name = root.has("name") ? root["name"].text() : "spring_chain";
  Field mf = root.required("masses");
  p.masses = mf.numbers("kg");
  for (size_t i = 0; i < p.masses.size(); ++i) mf.at(i).positive("kg");
  if (p.masses.size() < 1) mf.fail("at least one mass is required");
  if (p.masses.size() > static_cast<size_t>(kMaxCoordinates))
    mf.fail("at most " + std::to_string(kMaxCoordinates) + " masses are supported");
  const size_t n = p.masses.size();
  Field kf = root["springs"];
  if (n > 1 || kf.defined()) {
    p.springs = root.required("springs").numbers("N/m");
    if (p.springs.size() != n - 1)
      kf.fail("expected " + std::to_string(n - 1) + " springs (one between each pair of masses)");
    for (size_t i = 0; i < p.springs.size(); ++i) kf.at(i).positive("N/m");
  }
  if (root.has("dampers")) {
    Field df = root["dampers"];
    p.dampers = df.numbers("N s/m");
    if (p.dampers.size() != n - 1) df.fail("expected " + std::to_string(n - 1) + " dampers");
    for (size_t i = 0; i < p.dampers.size(); ++i) df.at(i).non_negative("N s/m");
  }
  p.input = parse_inputs(root, 1, {"F"})[0];
  std::set<std::string> seen;
  if (root.has("sensors")) {
    for (const Field& f : root["sensors"].items()) {
      Sensor s = parse_sensor(f, {"position", "velocity", "acceleration"}, seen);
      f.only_keys({"name", "kind", "mass"});
      Field m = f.required("mass");
      s.index = m.integer_at_least(1) - 1;
      if (s.index >= static_cast<int>(n)) m.fail("there are only " + std::to_string(n) + " masses");
      p.sensors.push_back(s);
    }
  }
  return std::make_shared<SpringChain>(p);
}

// A point of a body: `at: x` along a beam, `at: [x, y]` in a rigid body's or the ground's frame.
MbPoint parse_point(const Field& f, int body, const PlanarMultibodyParams& p) {
  MbPoint pt;
  pt.body = body;
  if (!f.defined()) return pt;
  if (body >= 0 && p.bodies[body].beam) {
    pt.x = f.in_range(0.0, p.bodies[body].props.L, "m");
    return pt;
  }
  const std::vector<double> xy = f.numbers("m");
  if (xy.size() != 2) f.fail("expected [x, y] in the body's frame [m]");
  pt.x = xy[0];
  pt.y = xy[1];
  return pt;
}

int body_index(const Field& f, const PlanarMultibodyParams& p, bool ground_ok) {
  const std::string n = f.text();
  if (ground_ok && n == "ground") return -1;
  for (size_t b = 0; b < p.bodies.size(); ++b)
    if (p.bodies[b].name == n) return static_cast<int>(b);
  std::vector<std::string> names;
  if (ground_ok) names.push_back("ground");
  for (const MbBody& b : p.bodies) names.push_back(b.name);
  f.fail("no body of that name (the bodies: " + join(names) + ")");
  return -1;
}

std::shared_ptr<Model> load_planar_multibody(const Field& root) {
  root.only_keys({"name", "type", "gravity", "bodies", "joints", "loops", "inputs", "sensors",
                  "effects", "notes"});
  PlanarMultibodyParams p;
  p.name = root.has("name") ? root["name"].text() : "planar_multibody";
  p.gravity = root.has("gravity") ? root["gravity"].non_negative("m/s^2") : 0.0;
  std::set<std::string> names;
  for (const Field& f : root.required("bodies").items()) {
    MbBody b;
    b.name = f.required("name").text();
    if (b.name.empty() || b.name == "ground" || !names.insert(b.name).second)
      f["name"].fail("body names must be unique, non-empty and not 'ground'");
    if (f.has("beam")) {
      f.only_keys({"name", "beam"});
      Field bf = f["beam"];
      bf.only_keys({"length", "E", "I", "rho", "modes", "zeta", "h", "elements"});
      b.beam = true;
      b.props.L = bf.required("length").positive("m");
      parse_beam(bf, 24, b.props, b.modes, b.zeta, b.h);
    } else {
      f.only_keys({"name", "mass", "com", "inertia"});
      b.mass = f.required("mass").positive("kg");
      b.inertia = f.required("inertia").non_negative("kg m^2");
      if (f.has("com")) {
        const std::vector<double> c = f["com"].numbers("m");
        if (c.size() != 2) f["com"].fail("expected [x, y] in the body's frame [m]");
        b.cx = c[0];
        b.cy = c[1];
      }
    }
    p.bodies.push_back(b);
  }
  if (p.bodies.empty()) root["bodies"].fail("at least one body is required");
  // Joints, then ordered parents first.
  std::vector<MbJoint> joints;
  std::vector<Field> jfields = root.required("joints").items();
  std::vector<int> joint_of(p.bodies.size(), -1);
  std::set<std::string> jnames;
  for (size_t j = 0; j < jfields.size(); ++j) {
    const Field& f = jfields[j];
    f.only_keys({"name", "type", "parent", "at", "child", "angle", "active", "damping", "initial"});
    MbJoint J;
    J.name = f.required("name").text();
    if (J.name.empty() || J.name == "t" || !jnames.insert(J.name).second)
      f["name"].fail("joint names must be unique, non-empty and not 't'");
    const std::string type = f.required("type").one_of({"revolute", "prismatic", "fixed"});
    J.type = type == "revolute"    ? MbJoint::Type::revolute
             : type == "prismatic" ? MbJoint::Type::prismatic
                                   : MbJoint::Type::fixed;
    const int parent = body_index(f.required("parent"), p, true);
    J.at = parse_point(f["at"], parent, p);
    J.child = body_index(f.required("child"), p, false);
    if (J.child == parent) f["child"].fail("a joint cannot join a body to itself");
    if (joint_of[J.child] >= 0)
      f["child"].fail("body " + p.bodies[J.child].name + " is already the child of joint " +
                      joints[joint_of[J.child]].name +
                      ": a body has one parent joint; close a kinematic loop with `loops:`");
    joint_of[J.child] = static_cast<int>(j);
    J.angle = f.number_or("angle", 0.0, "rad");
    J.active = f.has("active") && f["active"].boolean();
    if (J.active && J.type == MbJoint::Type::fixed)
      f["active"].fail("a fixed joint has no coordinate to drive");
    J.damping = f.non_negative_or("damping", 0.0,
                                  J.type == MbJoint::Type::prismatic ? "N s/m" : "N m s/rad");
    J.initial = f.number_or("initial", 0.0, J.type == MbJoint::Type::prismatic ? "m" : "rad");
    J.source = static_cast<int>(j);
    joints.push_back(J);
  }
  for (size_t b = 0; b < p.bodies.size(); ++b)
    if (joint_of[b] < 0)
      root["joints"].fail("body " + p.bodies[b].name +
                          " is the child of no joint (every body hangs from the ground or another "
                          "body by one joint)");
  std::vector<bool> placed(p.bodies.size(), false), used(joints.size(), false);
  while (p.joints.size() < joints.size()) {
    bool progress = false;
    for (size_t j = 0; j < joints.size(); ++j) {
      if (used[j]) continue;
      const int par = joints[j].at.body;
      if (par >= 0 && !placed[par]) continue;
      used[j] = true;
      placed[joints[j].child] = true;
      p.joints.push_back(joints[j]);
      progress = true;
    }
    if (!progress)
      root["joints"].fail(
          "the joints form a cycle without the ground (a body that is its own "
          "ancestor); close kinematic loops with `loops:`");
  }
  if (root.has("loops")) {
    std::set<std::string> lnames;
    for (const Field& f : root["loops"].items()) {
      f.only_keys({"name", "a", "b"});
      MbLoop L;
      L.name = f.required("name").text();
      if (L.name.empty() || !lnames.insert(L.name).second)
        f["name"].fail("loop names must be unique and non-empty");
      for (int side = 0; side < 2; ++side) {
        Field e = f.required(side == 0 ? "a" : "b");
        e.only_keys({"body", "at"});
        const int b = body_index(e.required("body"), p, true);
        (side == 0 ? L.a : L.b) = parse_point(e["at"], b, p);
      }
      if (L.a.body == L.b.body) f["b"].fail("a loop joins two different bodies");
      p.loops.push_back(L);
    }
  }
  std::vector<std::string> def;
  for (const MbJoint& J : p.joints)
    if (J.active) def.push_back((J.type == MbJoint::Type::prismatic ? "F_" : "tau_") + J.name);
  if (def.empty()) root["joints"].fail("no joint is active: mark the driven joints `active: true`");
  p.inputs = parse_inputs(root, def.size(), def);
  const std::vector<std::string> kinds = {
      "joint_position", "joint_velocity", "joint_acceleration", "point_x", "point_y", "point_vx",
      "point_vy",       "point_ax",       "point_ay",           "angle",   "strain",  "deflection"};
  std::set<std::string> seen;
  if (root.has("sensors")) {
    for (const Field& f : root["sensors"].items()) {
      Sensor s = parse_sensor(f, kinds, seen);
      const std::string& k = s.kind;
      MbPoint pt;
      double scale = 1.0;
      if (k.rfind("joint_", 0) == 0) {
        f.only_keys({"name", "kind", "joint"});
        Field jf = f.required("joint");
        const std::string jn = jf.text();
        s.index = -1;
        for (size_t j = 0; j < p.joints.size(); ++j)
          if (p.joints[j].name == jn) s.index = static_cast<int>(j);
        if (s.index < 0) jf.fail("no joint of that name");
        if (p.joints[s.index].type == MbJoint::Type::fixed)
          jf.fail("a fixed joint has no coordinate to measure");
        s.unit = p.joints[s.index].type == MbJoint::Type::revolute ? "rad" : "m";
      } else {
        f.only_keys({"name", "kind", "body", "at", "deflection_scale"});
        if (f.has("deflection_scale") && (k == "strain" || k == "deflection"))
          f["deflection_scale"].fail("applies to point and angle sensors only");
        scale = f.has("deflection_scale") ? f["deflection_scale"].in_range(0.0, 1.0, "-") : 1.0;
        const int b = body_index(f.required("body"), p, false);
        pt = parse_point(f["at"], b, p);
        s.index = b;
        s.x = pt.x;
        if ((k == "strain" || k == "deflection") && !p.bodies[b].beam)
          f["body"].fail("a " + k + " sensor needs a beam body");
        if (k == "strain" && !(p.bodies[b].h > 0))
          f["kind"].fail("a strain sensor needs the beam's h (thickness [m]) > 0");
        s.unit = k == "strain" ? "-" : k == "angle" ? "rad" : "m";
      }
      if (k.find("velocity") != std::string::npos || k == "point_vx" || k == "point_vy") {
        s.level = Level::velocity;
        s.unit += "/s";
      }
      if (k.find("acceleration") != std::string::npos || k == "point_ax" || k == "point_ay") {
        s.level = Level::acceleration;
        s.unit += "/s^2";
      }
      p.sensors.push_back(s);
      p.sensor_points.push_back(pt);
      p.deflection_scale.push_back(scale);
    }
  }
  try {
    return std::make_shared<PlanarMultibody>(p);
  } catch (const InputError& e) {
    throw InputError(root.file() + ": " + e.what());
  }
}

}  // namespace

// Trajectory files have one column per input, coordinate, velocity and sensor: names must differ.
void check_unique_columns(const Model& m, const Field& root) {
  std::set<std::string> taken;
  for (const auto& c : m.coordinates()) {
    taken.insert(c);
    taken.insert(c + "_dot");
  }
  for (const auto& u : m.inputs())
    if (taken.count(u))
      root["inputs"].fail("input name '" + u +
                          "' clashes with a coordinate name of the model "
                          "(trajectory columns must be unique)");
  taken.insert(m.inputs().begin(), m.inputs().end());
  for (int i = 0; i < m.ny(); ++i)
    if (taken.count(m.sensors()[i].name))
      root["sensors"].at(i)["name"].fail(
          "clashes with an input or coordinate name of the model (trajectory columns must be "
          "unique); choose another sensor name");
}

std::shared_ptr<Model> load_model(const Field& root) {
  if (!root.is_map()) root.fail("a model must be a YAML map with a 'type' field");
  std::string type = root.required("type").one_of(model_types());
  std::shared_ptr<Model> m = type == "flexible_link"  ? load_flexible_link(root)
                             : type == "serial_arm"   ? load_serial_arm(root)
                             : type == "spring_chain" ? load_spring_chain(root)
                             : type == "spatial_arm"  ? load_spatial_arm(root)
                                                      : load_planar_multibody(root);
  m = with_effects(m, parse_effects(root["effects"], *m));
  check_unique_columns(*m, root);
  return m;
}

namespace {

YAML::Node effect_node(const EffectSpec& e) {
  YAML::Node n(YAML::NodeType::Map);
  n.SetStyle(YAML::EmitterStyle::Flow);
  n["type"] = e.type;
  if (!e.input.empty()) n["input"] = e.input;
  if (!e.sensor.empty()) n["sensor"] = e.sensor;
  for (const auto& [k, v] : e.parameters) n[k] = v;
  if (!e.gains.empty()) {
    YAML::Node g(YAML::NodeType::Map);
    for (const auto& [k, v] : e.gains) g[k] = v;
    n["gains"] = g;
  }
  return n;
}

// The node at a dotted path with indices ("joints[1].stiffness"), created where missing.
void set_at(YAML::Node root, const std::string& path, double value) {
  YAML::Node n = root;
  size_t start = 0;
  while (true) {
    const size_t dot = path.find('.', start);
    std::string part =
        path.substr(start, dot == std::string::npos ? std::string::npos : dot - start);
    int index = -1;
    if (const size_t b = part.find('['); b != std::string::npos) {
      index = std::stoi(part.substr(b + 1));
      part = part.substr(0, b);
    }
    YAML::Node next = n[part];  // binds (a Node's operator= would assign through it)
    if (index >= 0) next.reset(YAML::Node(next[static_cast<size_t>(index)]));
    if (dot == std::string::npos) {
      next = value;
      return;
    }
    n.reset(next);
    start = dot + 1;
  }
}

}  // namespace

std::string model_file_with(const YAML::Node& root, const Model& model,
                            const std::vector<EffectSpec>& add,
                            const std::vector<std::pair<std::string, double>>& set,
                            const std::vector<EffectSpec>& existing) {
  YAML::Node n = YAML::Clone(root);
  if (!existing.empty()) {
    n["effects"] = YAML::Node(YAML::NodeType::Sequence);
    for (const EffectSpec& e : existing) n["effects"].push_back(effect_node(e));
  }
  if (!add.empty()) {
    YAML::Node list = n["effects"];
    if (!list.IsDefined() || list.IsNull() || !list.IsSequence()) {
      n["effects"] = YAML::Node(YAML::NodeType::Sequence);
      list = n["effects"];
    }
    for (const EffectSpec& e : add) list.push_back(effect_node(e));
  }
  const std::vector<ModelParameter> params = model.parameters();
  for (const auto& [name_, value] : set) {
    const std::string& name = name_;  // (a structured binding cannot be captured before C++20)
    const auto it = std::find_if(params.begin(), params.end(),
                                 [&](const ModelParameter& p) { return p.name == name; });
    if (it == params.end()) throw InputError("model " + model.name() + " has no parameter " + name);
    set_at(n, it->path, value);
  }
  YAML::Emitter out;
  out.SetDoublePrecision(10);
  out << n;
  return std::string(out.c_str()) + "\n";
}

std::shared_ptr<Model> load_model_file(const std::string& path) {
  return load_model(Field::load_file(path));
}

std::shared_ptr<Model> load_model_text(const std::string& text, const std::string& origin) {
  return load_model(Field::load_string(text, origin));
}

}  // namespace flexinv
