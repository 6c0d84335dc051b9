// `type: spatial_arm` model files: the arm's kinematic chain and inertias from a URDF read with
// urdfdom (Debian's liburdfdom-dev, the field's parser), the joints' roles (active rigid, active
// elastic, locked) and the sensors from the YAML. Schema: docs/models.md, *spatial_arm*.
#include "problems/urdf_io.hpp"

#include <console_bridge/console.h>
#include <urdf_parser/urdf_parser.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <mutex>
#include <set>

#include "problems/spatial_arm.hpp"
#include "problems/text.hpp"

namespace flexinv {

namespace {

// urdfdom reports through console_bridge: collect its messages for the error we throw.
class CollectMessages : public console_bridge::OutputHandler {
 public:
  void log(const std::string& text, console_bridge::LogLevel level, const char*, int) override {
    if (level >= console_bridge::CONSOLE_BRIDGE_LOG_WARN)
      text_ += (text_.empty() ? "" : "; ") + text;
  }
  std::string text_;
};

urdf::ModelInterfaceSharedPtr parse_urdf(const std::string& xml, const std::string& file) {
  static std::mutex mutex;  // console_bridge's handler is process-wide
  std::lock_guard<std::mutex> lock(mutex);
  CollectMessages messages;
  console_bridge::useOutputHandler(&messages);
  urdf::ModelInterfaceSharedPtr model = urdf::parseURDF(xml);
  console_bridge::restorePreviousOutputHandler();
  if (!model)
    throw InputError(file + ": not a valid URDF (urdfdom: " +
                     (messages.text_.empty() ? "no message" : messages.text_) + ")");
  return model;
}

struct Pose {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d p = Eigen::Vector3d::Zero();
  Pose operator*(const Pose& b) const { return {R * b.R, p + R * b.p}; }
};
Pose pose_of(const urdf::Pose& u) {
  double x, y, z, w;
  u.rotation.getQuaternion(x, y, z, w);
  return {Eigen::Quaterniond(w, x, y, z).normalized().toRotationMatrix(),
          {u.position.x, u.position.y, u.position.z}};
}
Eigen::Vector3d vec_of(const urdf::Vector3& v) { return {v.x, v.y, v.z}; }

// The pose of a joint's motion by q (rotation about or translation along its axis).
Pose motion(const urdf::Joint& j, double q) {
  const Eigen::Vector3d a = vec_of(j.axis).normalized();
  if (j.type == urdf::Joint::PRISMATIC) return {Eigen::Matrix3d::Identity(), q * a};
  return {Eigen::AngleAxisd(q, a).toRotationMatrix(), Eigen::Vector3d::Zero()};
}

bool movable(const urdf::Joint& j) {
  return j.type == urdf::Joint::REVOLUTE || j.type == urdf::Joint::CONTINUOUS ||
         j.type == urdf::Joint::PRISMATIC;
}

std::string urdf_type(const urdf::Joint& j) {
  switch (j.type) {
    case urdf::Joint::REVOLUTE:
      return "revolute";
    case urdf::Joint::CONTINUOUS:
      return "continuous";
    case urdf::Joint::PRISMATIC:
      return "prismatic";
    case urdf::Joint::FLOATING:
      return "floating";
    case urdf::Joint::PLANAR:
      return "planar";
    case urdf::Joint::FIXED:
      return "fixed";
    default:
      return "unknown";
  }
}

// The URDF file a model refers to: relative to `dir` (the model file's directory), in it or
// below it (a server reads files only under its data directory, and the model file is there).
std::string urdf_path(const Field& f, const std::filesystem::path& dir) {
  const std::string name = f.text();
  const std::filesystem::path rel(name);
  if (rel.empty() || rel.is_absolute())
    f.fail("expected a path relative to the model file's directory");
  for (const auto& part : rel)
    if (part == "..")
      f.fail("the URDF must be in the model file's directory or below it (no '..')");
  // Nor through a symbolic link that leads elsewhere.
  std::error_code ec;
  const auto real = std::filesystem::weakly_canonical(dir / rel, ec);
  const auto home = std::filesystem::weakly_canonical(dir.empty() ? "." : dir, ec);
  if (!ec) {
    const auto [a, b] = std::mismatch(home.begin(), home.end(), real.begin(), real.end());
    if (a != home.end())
      f.fail("the URDF resolves to " + real.string() + ", outside the model file's directory " +
             home.string() + " (a symbolic link?)");
  }
  return (dir / rel).string();
}

// Mass, centre of mass and inertia merged into one body.
struct Lump {
  double m = 0;
  Eigen::Vector3d mc = Eigen::Vector3d::Zero();
  std::vector<std::pair<double, std::pair<Eigen::Vector3d, Eigen::Matrix3d>>> parts;
  void add(double mass, const Eigen::Vector3d& c, const Eigen::Matrix3d& I) {
    m += mass;
    mc += mass * c;
    parts.push_back({mass, {c, I}});
  }
  void into(SpatialBody& B) const {
    B.mass = m;
    B.com = m > 0 ? Eigen::Vector3d(mc / m) : Eigen::Vector3d::Zero();
    B.inertia.setZero();
    for (const auto& [mass, ci] : parts) {
      const Eigen::Vector3d d = ci.first - B.com;
      B.inertia +=
          ci.second + mass * (d.squaredNorm() * Eigen::Matrix3d::Identity() - d * d.transpose());
    }
  }
};

}  // namespace

namespace {

// Builds the SpatialArmParams of a `type: spatial_arm` file step by step: the URDF, the chain,
// every joint's role, the bodies (the tree walked and merged), a payload, inputs and sensors.
struct UrdfArm {
  const Field& root;
  SpatialArmParams p;
  std::string file;
  urdf::ModelInterfaceSharedPtr U;
  std::string base, ee;
  std::vector<urdf::JointConstSharedPtr> chain;
  std::map<std::string, double> locked;
  std::map<std::string, SpatialJoint> active;
  std::map<std::string, int> body_of;
  std::map<std::string, Pose> pose_in_body;
  std::vector<Lump> lumps;
  std::vector<std::string> merged_locked;

  explicit UrdfArm(const Field& r) : root(r) {}

  void read() {
    const Field uf = root.required("urdf");
    std::string xml;
    if (root.has(
            "urdf_xml")) {  // embedded by embed_urdf (a request's model: hashed, self-contained)
      file = uf.text();
      xml = root["urdf_xml"].text();
    } else {
      if (root.file().empty() || root.file().front() == '<' ||
          root.file().find(": model") != std::string::npos)
        uf.fail("a model given as text cannot refer to a URDF file: write the model to a file");
      file = urdf_path(uf, std::filesystem::path(root.file()).parent_path());
      try {
        xml = read_text_file(file);
      } catch (const InputError& e) {
        uf.fail(e.what());
      }
    }
    U = parse_urdf(xml, file);
  }

  void find_chain() {
    // The chain: from the end-effector link up to the base.
    base = root.has("base") ? root["base"].text() : U->getRoot()->name;
    if (!U->getLink(base)) root["base"].fail("the URDF has no link '" + base + "'");
    const Field eef = root.required("end_effector");
    ee = eef.text();
    if (!U->getLink(ee)) eef.fail("the URDF has no link '" + ee + "'");
    for (urdf::LinkConstSharedPtr l = U->getLink(ee); l->name != base; l = l->getParent()) {
      if (!l->parent_joint)
        eef.fail("link '" + ee + "' does not hang from the base link '" + base + "'");
      chain.insert(chain.begin(), l->parent_joint);
    }
  }

  void joint_roles() {
    // Every joint's role.
    std::set<std::string> on_chain;
    for (const auto& j : chain) on_chain.insert(j->name);
    const Field jf = root.required("joints");
    if (!jf.is_map())
      jf.fail("expected a map joint name: {type: rigid|elastic, …} or {locked: angle}");
    for (const auto& kv : jf.node()) {
      const std::string name = kv.first.as<std::string>();
      const Field f = jf[name];
      const urdf::JointConstSharedPtr J = U->getJoint(name);
      if (!J) f.fail("the URDF has no joint '" + name + "'");
      if (!movable(*J))
        f.fail("joint '" + name + "' is " + urdf_type(*J) +
               ": only revolute, continuous and prismatic joints move");
      const bool bounded =
          J->type != urdf::Joint::CONTINUOUS && J->limits && J->limits->upper > J->limits->lower;
      const std::string unit = J->type == urdf::Joint::PRISMATIC ? "m" : "rad";
      auto within = [&](const Field& v) {
        const double x = v.number(unit);
        if (bounded && (x < J->limits->lower || x > J->limits->upper))
          v.fail("outside the URDF's limits [" + num_text(J->limits->lower) + ", " +
                 num_text(J->limits->upper) + "] " + unit);
        return x;
      };
      if (f.has("locked")) {
        f.only_keys({"locked"});
        locked[name] = within(f["locked"]);
        continue;
      }
      if (!on_chain.count(name))
        f.fail("joint '" + name + "' is not on the chain from " + base + " to " + ee +
               ": it can only be locked ({locked: angle})");
      SpatialJoint S;
      S.name = name;
      const std::string type = f.required("type").one_of({"rigid", "elastic"});
      S.elastic = type == "elastic";
      if (S.elastic) {
        f.only_keys({"type", "stiffness", "damping", "motor_inertia", "motor_viscous", "gear_ratio",
                     "initial"});
        S.stiffness = f.required("stiffness").positive(unit == "m" ? "N/m" : "N m/rad");
        S.damping = f.non_negative_or("damping", 0.0, unit == "m" ? "N s/m" : "N m s/rad");
        S.motor_inertia = f.required("motor_inertia").positive("kg m^2");
      } else {
        f.only_keys({"type", "motor_inertia", "motor_viscous", "gear_ratio", "initial"});
        S.motor_inertia = f.non_negative_or("motor_inertia", 0.0, "kg m^2");
      }
      S.motor_viscous =
          f.non_negative_or("motor_viscous", 0.0, unit == "m" ? "N s/m" : "N m s/rad");
      S.gear_ratio = f.positive_or("gear_ratio", 1.0, "-");
      S.initial = f.has("initial") ? within(f["initial"]) : 0.0;
      if (bounded) {
        S.lower = J->limits->lower;
        S.upper = J->limits->upper;
      }
      active[name] = S;
    }
    for (const auto& j : chain)
      if (movable(*j) && !active.count(j->name) && !locked.count(j->name))
        jf.fail("joint '" + j->name + "' (" + urdf_type(*j) + ", on the chain from " + base +
                " to " + ee + ") is neither active nor locked: add `" + j->name +
                ": {type: rigid}`, `{type: elastic, …}` or `{locked: angle}`");
  }

  void walk_bodies() {
    // Walk the tree from the base: each active chain joint starts a body; everything else is
    // merged into the body it hangs from, at its locked angle (0 for joints the file does not
    // list).
    lumps.assign(1, Lump{});
    p.bodies.push_back({});
    p.bodies[0].name = base;
    std::vector<urdf::LinkConstSharedPtr> stack = {U->getLink(base)};
    body_of[base] = 0;
    pose_in_body[base] = Pose{};
    while (!stack.empty()) {
      const urdf::LinkConstSharedPtr L = stack.back();
      stack.pop_back();
      const int b = body_of[L->name];
      const Pose T = pose_in_body[L->name];
      p.bodies[static_cast<size_t>(b)].merged.push_back(L->name);
      if (L->inertial) {
        const urdf::Inertial& in = *L->inertial;
        const Pose Ti = T * pose_of(in.origin);
        Eigen::Matrix3d I;
        I << in.ixx, in.ixy, in.ixz, in.ixy, in.iyy, in.iyz, in.ixz, in.iyz, in.izz;
        if (in.mass < 0) root["urdf"].fail("link '" + L->name + "' has a negative mass");
        lumps[static_cast<size_t>(b)].add(in.mass, Ti.p, Ti.R * I * Ti.R.transpose());
      }
      for (const urdf::JointSharedPtr& J : L->child_joints) {
        if (J->mimic)
          root["urdf"].fail("joint '" + J->name + "' mimics '" + J->mimic->joint_name +
                            "': mimic joints are not supported (lock it, or describe the coupling "
                            "as two joints)");
        if (J->type == urdf::Joint::FLOATING || J->type == urdf::Joint::PLANAR ||
            J->type == urdf::Joint::UNKNOWN)
          root["urdf"].fail(
              "joint '" + J->name + "' is " + urdf_type(*J) +
              ": a serial arm has revolute, continuous, prismatic and fixed joints only");
        const Pose Tj = T * pose_of(J->parent_to_joint_origin_transform);
        const std::string child = J->child_link_name;
        if (active.count(J->name)) {
          SpatialJoint S = active[J->name];
          S.type = J->type == urdf::Joint::PRISMATIC ? SpatialJoint::Type::prismatic
                                                     : SpatialJoint::Type::revolute;
          if (vec_of(J->axis).norm() < 1e-12)
            root["urdf"].fail("joint '" + J->name + "' has a zero axis");
          S.axis = vec_of(J->axis).normalized();
          S.R = Tj.R;
          S.p = Tj.p;
          // Body index = position among the active joints along the chain.
          int index = 0;
          for (const auto& c : chain) {
            if (c->name == J->name) break;
            index += active.count(c->name) ? 1 : 0;
          }
          if (static_cast<int>(p.joints.size()) != index)
            throw std::logic_error("load_spatial_arm: chain order");
          p.joints.push_back(S);
          p.bodies.push_back({});
          p.bodies.back().name = child;
          lumps.emplace_back();
          body_of[child] = static_cast<int>(p.joints.size());
          pose_in_body[child] = Pose{};
        } else {
          const double q = locked.count(J->name) ? locked[J->name] : 0.0;
          if (movable(*J)) merged_locked.push_back(J->name + " = " + num_text(q));
          body_of[child] = b;
          pose_in_body[child] = Tj * motion(*J, movable(*J) ? q : 0.0);
        }
        stack.push_back(U->getLink(child));
      }
    }
    if (p.joints.empty())
      root["joints"].fail(
          "no joint is active: give at least one `{type: rigid}` or `{type: elastic, …}`");
  }

  void payload() {
    // A payload: a point mass (and inertia about it) fixed to a link.
    if (root.has("payload")) {
      const Field pl = root["payload"];
      pl.only_keys({"link", "mass", "at", "inertia"});
      const std::string link = pl.required("link").text();
      if (!body_of.count(link)) pl["link"].fail("no link '" + link + "' below the base");
      std::vector<double> at = pl.has("at") ? pl["at"].numbers("m") : std::vector<double>{0, 0, 0};
      if (at.size() != 3) pl["at"].fail("expected 3 numbers [x, y, z] in the link's frame");
      const double Ip = pl.non_negative_or("inertia", 0.0, "kg m^2");
      const Pose T = pose_in_body[link];
      lumps[static_cast<size_t>(body_of[link])].add(
          pl.required("mass").non_negative("kg"), T.p + T.R * Eigen::Vector3d(at[0], at[1], at[2]),
          Ip * Eigen::Matrix3d::Identity());
    }
    for (size_t b = 0; b < lumps.size(); ++b) lumps[b].into(p.bodies[b]);
  }

  void inputs() {
    std::vector<std::string> def;
    for (const SpatialJoint& J : p.joints)
      def.push_back((J.type == SpatialJoint::Type::prismatic ? "F_" : "tau_") + J.name);
    if (root.has("inputs")) {
      p.inputs = root["inputs"].texts();
      if (p.inputs.size() != p.joints.size())
        root["inputs"].fail("expected " + std::to_string(p.joints.size()) +
                            " input name(s), one per active joint");
      std::set<std::string> seen;
      for (const auto& s : p.inputs)
        if (s.empty() || s == "t" || !seen.insert(s).second)
          root["inputs"].fail("input names must be unique, non-empty and not 't'");
    } else {
      p.inputs = def;
    }
  }

  void sensors() {
    static const std::vector<std::pair<std::string, SpatialSensor>> kinds = {
        {"joint_angle", SpatialSensor::joint_angle},
        {"joint_velocity", SpatialSensor::joint_velocity},
        {"motor_angle", SpatialSensor::motor_angle},
        {"motor_velocity", SpatialSensor::motor_velocity},
        {"spring_torque", SpatialSensor::spring_torque},
        {"point_x", SpatialSensor::point_x},
        {"point_y", SpatialSensor::point_y},
        {"point_z", SpatialSensor::point_z},
        {"point_vx", SpatialSensor::point_vx},
        {"point_vy", SpatialSensor::point_vy},
        {"point_vz", SpatialSensor::point_vz},
        {"point_ax", SpatialSensor::point_ax},
        {"point_ay", SpatialSensor::point_ay},
        {"point_az", SpatialSensor::point_az},
        {"rotation", SpatialSensor::rotation}};
    std::vector<std::string> kind_names;
    for (const auto& k : kinds) kind_names.push_back(k.first);
    std::set<std::string> seen;
    if (root.has("sensors")) {
      for (const Field& f : root["sensors"].items()) {
        Sensor s;
        s.name = f.required("name").text();
        if (s.name.empty() || s.name == "t")
          f["name"].fail("sensor names must be non-empty and not 't'");
        if (!seen.insert(s.name).second) f["name"].fail("duplicate sensor name");
        s.kind = f.required("kind").one_of(kind_names);
        SpatialSensor kind = SpatialSensor::joint_angle;
        for (const auto& k : kinds)
          if (k.first == s.kind) kind = k.second;
        Eigen::Vector3d at = Eigen::Vector3d::Zero();
        if (kind <= SpatialSensor::spring_torque) {
          f.only_keys({"name", "kind", "joint"});
          const std::string j = f.required("joint").text();
          s.index = -1;
          for (size_t i = 0; i < p.joints.size(); ++i)
            if (p.joints[i].name == j) s.index = static_cast<int>(i);
          if (s.index < 0) f["joint"].fail("no active joint '" + j + "'");
          const SpatialJoint& J = p.joints[static_cast<size_t>(s.index)];
          if (kind >= SpatialSensor::motor_angle && !J.elastic)
            f["joint"].fail("joint " + j + " is rigid; " + s.kind + " needs an elastic joint");
          const bool lin = J.type == SpatialJoint::Type::prismatic;
          s.unit =
              kind == SpatialSensor::spring_torque ? (lin ? "N" : "N m")
              : (kind == SpatialSensor::joint_velocity || kind == SpatialSensor::motor_velocity)
                  ? (lin ? "m/s" : "rad/s")
                  : (lin ? "m" : "rad");
          s.level = (kind == SpatialSensor::joint_velocity ||
                     kind == SpatialSensor::motor_velocity || kind == SpatialSensor::spring_torque)
                        ? Level::velocity
                        : Level::position;
        } else if (kind == SpatialSensor::rotation) {
          f.only_keys({"name", "kind", "link", "entry"});
          const std::string link = f.required("link").text();
          if (!body_of.count(link)) f["link"].fail("no link '" + link + "' below the base");
          const Field ef = f.required("entry");
          const std::vector<double> e = ef.numbers();
          if (e.size() != 2 || e[0] != std::floor(e[0]) || e[1] != std::floor(e[1]) || e[0] < 0 ||
              e[0] > 2 || e[1] < 0 || e[1] > 2)
            ef.fail(
                "expected [row, column], each 0, 1 or 2 (column j is the link's axis j in the "
                "world)");
          s.index = body_of[link];
          s.level = Level::position;
          s.unit = "-";
          p.sensors.push_back(s);
          p.kinds.push_back(kind);
          p.points.push_back(at);
          p.frames.push_back(pose_in_body[link].R);
          p.entries.push_back({static_cast<int>(e[0]), static_cast<int>(e[1])});
          continue;
        } else {
          f.only_keys({"name", "kind", "link", "at"});
          const std::string link = f.required("link").text();
          if (!body_of.count(link)) f["link"].fail("no link '" + link + "' below the base");
          std::vector<double> x = f.has("at") ? f["at"].numbers("m") : std::vector<double>{0, 0, 0};
          if (x.size() != 3) f["at"].fail("expected 3 numbers [x, y, z] in the link's frame");
          const Pose T = pose_in_body[link];
          at = T.p + T.R * Eigen::Vector3d(x[0], x[1], x[2]);
          s.index = body_of[link];
          s.level = kind <= SpatialSensor::point_z    ? Level::position
                    : kind <= SpatialSensor::point_vz ? Level::velocity
                                                      : Level::acceleration;
          s.unit = s.level == Level::position ? "m" : s.level == Level::velocity ? "m/s" : "m/s^2";
        }
        p.sensors.push_back(s);
        p.kinds.push_back(kind);
        p.points.push_back(at);
        p.frames.push_back(Eigen::Matrix3d::Identity());
        p.entries.push_back({0, 0});
      }
    }
  }

  std::shared_ptr<Model> build() {
    read();
    find_chain();
    joint_roles();
    walk_bodies();
    payload();
    inputs();
    sensors();
    p.description = std::filesystem::path(file).filename().string() + ": " + base + " to " + ee +
                    ", active " + join([&] {
                      std::vector<std::string> a;
                      for (const SpatialJoint& J : p.joints)
                        a.push_back(J.name + (J.elastic ? " (elastic)" : ""));
                      return a;
                    }()) +
                    (merged_locked.empty() ? "" : "; locked " + join(merged_locked));
    return std::make_shared<SpatialArm>(p);
  }
};

}  // namespace

std::shared_ptr<Model> load_spatial_arm(const Field& root) {
  root.only_keys({"name", "type", "urdf", "urdf_xml", "base", "end_effector", "gravity", "joints",
                  "payload", "inputs", "sensors", "effects", "notes"});
  UrdfArm arm(root);
  arm.p.name = root.has("name") ? root["name"].text() : "spatial_arm";
  arm.p.gravity = root.has("gravity") ? root["gravity"].non_negative("m/s^2") : 0.0;
  return arm.build();
}

std::string embed_urdf(const std::string& model_yaml, const std::string& origin,
                       const std::filesystem::path& dir) {
  YAML::Node n;
  try {
    n = YAML::Load(model_yaml);
  } catch (const YAML::Exception&) {
    return model_yaml;  // the model's loader reports it
  }
  if (!n.IsMap() || !n["type"] || !n["type"].IsScalar() || n["type"].Scalar() != "spatial_arm" ||
      !n["urdf"] || !n["urdf"].IsScalar() || n["urdf_xml"])
    return model_yaml;
  const Field f(n["urdf"], origin, "urdf");
  const std::string file = urdf_path(f, dir);
  try {
    n["urdf_xml"] = read_text_file(file);
  } catch (const InputError& e) {
    f.fail(e.what());
  }
  YAML::Emitter out;
  out << n;
  return out.c_str();
}

}  // namespace flexinv
