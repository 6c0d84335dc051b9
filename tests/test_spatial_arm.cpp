// Spatial serial arms from URDF (issue #20): the recursive Newton–Euler equations against closed
// forms (a pendulum, a spherical pendulum), the planar serial arm as the planar special case,
// energy balance of an undamped free motion, the Sawyer URDF's mass and centre of mass walked
// independently through urdfdom, load errors, and rigid / dae inversions of the Sawyer replayed.
#include <gtest/gtest.h>
#include <urdf_parser/urdf_parser.h>

#include <complex>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>

#include "problems/model_io.hpp"
#include "problems/serial_arm.hpp"
#include "problems/spatial_arm.hpp"
#include "solvers/simulation/simulate.hpp"
#include "test_support.hpp"

namespace flexinv {
namespace {

namespace fs = std::filesystem;

// A model file and a URDF in a fresh directory; returns the model.
std::shared_ptr<Model> urdf_model(const std::string& tag, const std::string& urdf,
                                  const std::string& yaml) {
  const fs::path dir = fs::temp_directory_path() / ("flexinv_spatial_" + tag);
  fs::create_directories(dir);
  std::ofstream(dir / "arm.urdf") << urdf;
  std::ofstream(dir / "arm.yaml") << yaml;
  return load_model_file((dir / "arm.yaml").string());
}

const SpatialArm& spatial(const std::shared_ptr<Model>& m) {
  auto p = std::dynamic_pointer_cast<const SpatialArm>(m);
  if (!p) throw std::logic_error("not a spatial arm");
  return *p;
}

// One link on a revolute joint about y, its centre of mass at (l, 0, 0).
const char* kPendulumUrdf = R"(<robot name="pendulum">
  <link name="world"/>
  <link name="rod">
    <inertial><origin xyz="0.4 0 0" rpy="0 0 0"/><mass value="2.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.03"/></inertial>
  </link>
  <joint name="hinge" type="continuous">
    <origin xyz="0 0 1.0" rpy="0 0 0"/><parent link="world"/><child link="rod"/><axis xyz="0 1 0"/>
  </joint>
</robot>)";

TEST(SpatialArm, PendulumResidualIsTheClosedForm) {
  auto m = urdf_model("pendulum", kPendulumUrdf, R"(type: spatial_arm
urdf: arm.urdf
end_effector: rod
gravity: 9.81
joints: {hinge: {type: rigid}}
sensors:
  - {name: tip_z, kind: point_z, link: rod, at: [0.8, 0, 0]}
  - {name: tip_ax, kind: point_ax, link: rod, at: [0.8, 0, 0]}
)");
  const double mass = 2.0, l = 0.4, J = 0.03 + mass * l * l, g = 9.81;
  for (double th : {-1.0, 0.0, 0.3, 2.0}) {
    const Vec q = Vec::Constant(1, th), v = Vec::Constant(1, 1.7), a = Vec::Constant(1, -0.6),
              u = Vec::Constant(1, 0.25);
    // Rotating x toward −z about y: the centre of mass at z = 1 − l sin θ, V = m g z.
    const double r = J * a[0] - mass * g * l * std::cos(th) - u[0];
    EXPECT_NEAR(m->residual(0.0, q, v, a, u)[0], r, 1e-12);
    const Vec y = m->outputs(q, v, a);
    EXPECT_NEAR(y[0], 1.0 - 0.8 * std::sin(th), 1e-14);
    // ẍ of the tip x = 0.8 cos θ: −0.8 (sin θ θ̈ + cos θ θ̇²).
    EXPECT_NEAR(y[1], -0.8 * (std::sin(th) * a[0] + std::cos(th) * v[0] * v[0]), 1e-13);
  }
}

// A payload (point mass with an inertia) at the rod's end: the pendulum's closed form with it.
TEST(SpatialArm, PayloadAddsItsMassAndInertia) {
  auto m = urdf_model("payload", kPendulumUrdf, R"(type: spatial_arm
urdf: arm.urdf
end_effector: rod
gravity: 9.81
joints: {hinge: {type: rigid, motor_inertia: 0.01, gear_ratio: 5}}
payload: {link: rod, mass: 0.5, at: [0.8, 0, 0], inertia: 0.001}
)");
  const double J = 0.03 + 2.0 * 0.16 + 0.5 * 0.64 + 0.001 + 0.01 * 25, G = 5, g = 9.81;
  for (double th : {-0.4, 1.2}) {
    const Vec q = Vec::Constant(1, th), v = Vec::Constant(1, 0.7), a = Vec::Constant(1, 1.3),
              u = Vec::Constant(1, 0.2);
    const double r = J * a[0] - (2.0 * 0.4 + 0.5 * 0.8) * g * std::cos(th) - G * u[0];
    EXPECT_NEAR(m->residual(0.0, q, v, a, u)[0], r, 1e-12);
  }
  EXPECT_NEAR(spatial(m).total_mass(), 2.5, 1e-15);
}

// Two revolute joints with intersecting perpendicular axes (z, then y) and a point mass l below:
// the spherical pendulum, T = ½ m l² (θ̇² + sin²θ φ̇²), V = −m g l cos θ.
TEST(SpatialArm, SphericalPendulumResidualIsTheClosedForm) {
  auto m = urdf_model("spherical", R"(<robot name="spherical">
  <link name="world"/>
  <link name="gimbal"/>
  <link name="bob">
    <inertial><origin xyz="0 0 -0.7"/><mass value="1.5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
  <joint name="phi" type="continuous"><parent link="world"/><child link="gimbal"/><axis xyz="0 0 1"/></joint>
  <joint name="theta" type="continuous"><parent link="gimbal"/><child link="bob"/><axis xyz="0 1 0"/></joint>
</robot>)",
                      "type: spatial_arm\nurdf: arm.urdf\nend_effector: bob\ngravity: 9.81\n"
                      "joints: {phi: {type: rigid}, theta: {type: rigid}}\n");
  const double mass = 1.5, l = 0.7, g = 9.81, ml2 = mass * l * l;
  for (double th : {0.4, 1.1, 2.5}) {
    Vec q(2), v(2), a(2);
    q << 0.8, th;
    v << 1.3, -0.9;
    a << 0.5, 2.0;
    const Vec r = m->residual(0.0, q, v, a, Vec::Zero(2));
    const double s = std::sin(th), c = std::cos(th);
    EXPECT_NEAR(r[0], ml2 * (s * s * a[0] + 2 * s * c * v[1] * v[0]), 1e-12);
    EXPECT_NEAR(r[1], ml2 * a[1] - ml2 * s * c * v[0] * v[0] + mass * g * l * s, 1e-12);
  }
}

// The planar serial arm in the x–z plane (joints about −y, gravity along −z) with rigid and
// elastic joints, geared motors and joint masses: the same residual to rounding.
TEST(SpatialArm, PlanarSpecialCaseEqualsThePlanarSerialArm) {
  SerialArmParams s;
  s.gravity = 9.81;
  SpatialArmParams p;
  p.gravity = 9.81;
  p.bodies.resize(1);
  const double L[3] = {0.5, 0.4, 0.3}, mass[3] = {2.0, 1.2, 0.7}, com[3] = {0.2, 0.25, 0.1},
               I[3] = {0.05, 0.02, 0.004};
  for (int i = 0; i < 3; ++i) {
    ArmLink link;
    link.length = L[i];
    link.mass = mass[i];
    link.com = com[i];
    link.inertia = I[i];
    s.links.push_back(link);
    ArmJoint J;
    J.elastic = i != 1;
    J.stiffness = 300.0 + 100 * i;
    J.damping = 0.4;
    J.motor_inertia = 0.02;
    J.motor_viscous = 0.01;
    J.gear_ratio = i == 2 ? 3.0 : 1.0;
    s.joints.push_back(J);
    s.inputs.push_back("u" + std::to_string(i));
    SpatialJoint S;
    S.name = "j" + std::to_string(i);
    S.axis = -Eigen::Vector3d::UnitY();
    S.p = i == 0 ? Eigen::Vector3d::Zero() : Eigen::Vector3d(L[i - 1], 0, 0);
    S.elastic = J.elastic;
    S.stiffness = J.stiffness;
    S.damping = J.damping;
    S.motor_inertia = J.motor_inertia;
    S.motor_viscous = J.motor_viscous;
    S.gear_ratio = J.gear_ratio;
    p.joints.push_back(S);
    SpatialBody B;
    B.mass = mass[i];
    B.com = Eigen::Vector3d(com[i], 0, 0);
    B.inertia = Eigen::Vector3d(1e-3, I[i], 2e-3).asDiagonal();
    p.bodies.push_back(B);
    p.inputs.push_back(s.inputs.back());
  }
  SerialArm planar(s);
  SpatialArm arm(p);
  ASSERT_EQ(planar.nq(), arm.nq());
  ASSERT_EQ(planar.coordinates().size(), arm.coordinates().size());
  std::srand(7);
  for (int trial = 0; trial < 5; ++trial) {
    const Vec q = Vec::Random(arm.nq()), v = 2 * Vec::Random(arm.nq()),
              a = 3 * Vec::Random(arm.nq()), u = Vec::Random(arm.nu());
    const Vec rp = planar.residual(0.0, q, v, a, u), rs = arm.residual(0.0, q, v, a, u);
    EXPECT_LT((rp - rs).cwiseAbs().maxCoeff(), 1e-12 * std::max(1.0, rp.cwiseAbs().maxCoeff()))
        << "planar " << rp.transpose() << "\nspatial " << rs.transpose();
    EXPECT_NEAR(planar.kinetic_energy(q, v), arm.kinetic_energy(q, v), 1e-12);
    EXPECT_NEAR(planar.potential_energy(q), arm.potential_energy(q), 1e-12);
  }
}

// The Sawyer URDF walked here independently (urdfdom's tree, every joint at its locked or
// initial angle): the model's total mass and centre of mass are the URDF's.
TEST(SpatialArm, SawyerModelHasTheUrdfsMassAndCentreOfMass) {
  auto model = test::example_model("sawyer_3dof_elastic");
  const SpatialArm& arm = spatial(model);
  auto U = urdf::parseURDFFile(test::example("models/urdf/sawyer.urdf"));
  ASSERT_TRUE(U);
  std::map<std::string, double> angle = {{"right_j0", 0.0}, {"right_j1", -0.6}, {"right_j2", 0.0},
                                         {"right_j3", 1.4}, {"right_j4", 0.0},  {"right_j5", 0.6},
                                         {"right_j6", 0.0}, {"head_pan", 0.0}};
  double M = 0;
  Eigen::Vector3d mc = Eigen::Vector3d::Zero();
  std::function<void(const urdf::LinkConstSharedPtr&, const Eigen::Isometry3d&)> walk =
      [&](const urdf::LinkConstSharedPtr& L, const Eigen::Isometry3d& T) {
        if (L->inertial) {
          const auto& o = L->inertial->origin.position;
          M += L->inertial->mass;
          mc += L->inertial->mass * (T * Eigen::Vector3d(o.x, o.y, o.z));
        }
        for (const auto& J : L->child_joints) {
          const auto& o = J->parent_to_joint_origin_transform;
          double x, y, z, w;
          o.rotation.getQuaternion(x, y, z, w);
          Eigen::Isometry3d Tj = T *
                                 Eigen::Translation3d(o.position.x, o.position.y, o.position.z) *
                                 Eigen::Quaterniond(w, x, y, z);
          if (J->type == urdf::Joint::REVOLUTE || J->type == urdf::Joint::CONTINUOUS)
            Tj = Tj *
                 Eigen::AngleAxisd(angle.at(J->name),
                                   Eigen::Vector3d(J->axis.x, J->axis.y, J->axis.z).normalized());
          walk(U->getLink(J->child_link_name), Tj);
        }
      };
  walk(U->getRoot(), Eigen::Isometry3d::Identity());
  EXPECT_NEAR(arm.total_mass(), M, 1e-12 * M);
  EXPECT_LT((arm.center_of_mass(arm.initial_q()) - mc / M).norm(), 1e-12);
  EXPECT_GT(M, 20.0);  // the real arm: about 21 kg with the head
}

// Undamped, unforced, under gravity: T + V stays constant along the motion.
TEST(SpatialArm, UndampedFreeMotionConservesEnergy) {
  std::string yaml = read_text_file(test::example("models/sawyer_3dof_elastic.yaml"));
  for (size_t at = yaml.find("damping: 2"); at != std::string::npos; at = yaml.find("damping: 2"))
    yaml.replace(at, 10, "damping: 0");
  const fs::path dir = fs::temp_directory_path() / "flexinv_spatial_energy";
  fs::create_directories(dir / "urdf");
  fs::copy_file(test::example("models/urdf/sawyer.urdf"), dir / "urdf/sawyer.urdf",
                fs::copy_options::overwrite_existing);
  std::ofstream(dir / "sawyer.yaml") << yaml;
  auto m = load_model_file((dir / "sawyer.yaml").string());
  const Vec q0 = m->initial_q();
  Vec v0 = Vec::Zero(m->nq());
  v0 << 0.8, -0.5, 0.6, 1.0, -0.7, 0.2;
  const Vec t = Vec::LinSpaced(101, 0.0, 1.0);
  InputFunction zero = [](double, double* u) { u[0] = u[1] = u[2] = 0.0; };
  SimulationOptions opt;
  opt.rtol = 1e-11;
  opt.atol = 1e-13;
  SimulationResult r = simulate(*m, zero, q0, v0, t, opt);
  ASSERT_TRUE(r.ok) << r.message;
  const double E0 = m->kinetic_energy(q0, v0) + m->potential_energy(q0);
  double drift = 0, swing = 0;
  for (Eigen::Index k = 0; k < t.size(); ++k) {
    const Vec q = r.q.row(k).transpose(), v = r.v.row(k).transpose();
    drift = std::max(drift, std::abs(m->kinetic_energy(q, v) + m->potential_energy(q) - E0));
    swing = std::max(swing, std::abs(m->kinetic_energy(q, v) - m->kinetic_energy(q0, v0)));
  }
  EXPECT_GT(swing, 0.1);  // energy moves between kinetic and potential
  EXPECT_LT(drift, 1e-7 * std::abs(E0) + 1e-8);
}

TEST(SpatialArm, UrdfTheModelCannotRepresentIsRefusedByName) {
  const std::string head = "type: spatial_arm\nurdf: arm.urdf\nend_effector: rod\n";
  auto msg = [&](const std::string& tag, const std::string& urdf, const std::string& yaml) {
    return test::error_of([&] { urdf_model(tag, urdf, yaml); });
  };
  test::expect_contains(msg("e1", kPendulumUrdf, head + "joints: {}\n"),
                        {"hinge", "neither active nor locked"});
  test::expect_contains(msg("e2", kPendulumUrdf, head + "joints: {elbow: {type: rigid}}\n"),
                        {"no joint 'elbow'"});
  test::expect_contains(msg("e3", "<robot name='x'><link name='a'/>", head + "joints: {}\n"),
                        {"arm.urdf", "not a valid URDF"});
  std::string mimic = kPendulumUrdf;
  mimic.replace(mimic.find("</robot>"), 8,
                "<link name='finger'><inertial><mass value='0.1'/><inertia ixx='0' ixy='0' ixz='0' "
                "iyy='0' iyz='0' izz='0'/></inertial></link><joint name='f' type='revolute'>"
                "<parent link='rod'/><child link='finger'/><axis xyz='0 0 1'/><limit lower='-1' "
                "upper='1' effort='1' velocity='1'/><mimic joint='hinge'/></joint></robot>");
  test::expect_contains(msg("e4", mimic, head + "joints: {hinge: {type: rigid}}\n"),
                        {"joint 'f' mimics 'hinge'", "not supported"});
  std::string floating = kPendulumUrdf;
  floating.replace(floating.find("type=\"continuous\""), 17, "type=\"floating\"");
  test::expect_contains(msg("e5", floating, head + "joints: {hinge: {type: rigid}}\n"),
                        {"hinge", "floating"});
  test::expect_contains(
      msg("e6", kPendulumUrdf,
          "type: spatial_arm\nurdf: ../arm.urdf\nend_effector: rod\njoints: {}\n"),
      {"urdf", "no '..'"});
  // A symbolic link under the model's directory that leads out of it.
  {
    const fs::path dir = fs::temp_directory_path() / "flexinv_spatial_link";
    fs::create_directories(dir / "m");
    std::ofstream(dir / "outside.urdf") << kPendulumUrdf;
    fs::remove(dir / "m/arm.urdf");
    fs::create_symlink(dir / "outside.urdf", dir / "m/arm.urdf");
    std::ofstream(dir / "m/arm.yaml") << head << "joints: {hinge: {type: rigid}}\n";
    test::expect_contains(test::error_of([&] { load_model_file((dir / "m/arm.yaml").string()); }),
                          {"outside the model file's directory"});
  }
  test::expect_contains(test::error_of([] {
                          load_model_text(
                              "type: spatial_arm\nurdf: x.urdf\nend_effector: a\njoints: {}\n",
                              "<request>");
                        }),
                        {"given as text cannot refer to a URDF"});
  // A locked angle outside the URDF's limits.
  test::expect_contains(
      test::error_of([] {
        std::string y = read_text_file(test::example("models/sawyer_3dof_elastic.yaml"));
        y.replace(y.find("right_j5: {locked: 0.6}"), 23, "right_j5: {locked: 4.0}");
        load_model_text(y, test::example("models/sawyer_bad.yaml"));
      }),
      {"right_j5", "outside the URDF's limits"});
}

TEST(SpatialArm, SawyerRigidAndDaeInversionsReplay) {
  // bvp too: the hand is minimum phase, so its stable inverse is the causal one (dae's).
  for (const char* method : {"rigid", "dae", "bvp"}) {
    Request req = test::request_text(
        std::string("model: ../models/sawyer_3dof_elastic.yaml\nmethod: ") + method +
        "\noutput: [hand_x, hand_y, hand_z]\n"
        "path: {type: rest_to_rest, start: [0.7127, 0.1603, 0.1234], "
        "end: [0.6, -0.15, 0.3], duration: 2.0, order: 9}\n"
        "pre_actuation: 0.2\npost_actuation: 0.5\nsample_rate: 500\n");
    const InversionResult r = invert(req);
    ASSERT_TRUE(r.summary.usable()) << method << ": " << r.summary.message;
    EXPECT_LT(r.summary.replay_error_max, std::string(method) == "rigid" ? 1e-8 : 1e-6) << method;
    if (std::string(method) == "bvp")
      EXPECT_NE(r.summary.message.find("minimum phase: the stable inverse is the causal one"),
                std::string::npos)
          << r.summary.message;
  }
}

// Held over the whole horizon the hand output's inverse is unique (minimum phase): optimal's
// inputs are dae's, on the real seed-002 path.
TEST(SpatialArm, SawyerOptimalEqualsDaeWhereTheInverseIsUnique) {
  std::string base = read_text_file(test::example("requests/sawyer_dae.yaml"));
  const Request dae = test::request_text(base);
  base.replace(base.find("method: dae"), 11, "method: optimal");
  const Request opt =
      test::request_text(base + "optimal: {servo_whole_horizon: true, rest_at_end: false}\n");
  const InversionResult a = invert(dae), b = invert(opt);
  ASSERT_TRUE(a.summary.usable()) << a.summary.message;
  ASSERT_TRUE(b.summary.usable()) << b.summary.message;
  ASSERT_EQ(a.trajectory.u.rows(), b.trajectory.u.rows());
  const double peak = a.trajectory.u.cwiseAbs().maxCoeff();
  EXPECT_LT((a.trajectory.u - b.trajectory.u).cwiseAbs().maxCoeff(), 1e-6 * peak);
  EXPECT_LT(b.summary.replay_error_max, 1e-6);
}

// A request's model carries its URDF (as a samples path carries its CSV): a server parses it
// without the file, and the request's hash changes with the URDF's content.
TEST(SpatialArm, RequestsCarryTheirUrdfSoTheHashCoversIt) {
  const fs::path dir = fs::temp_directory_path() / "flexinv_spatial_request";
  fs::create_directories(dir / "models/urdf");
  fs::create_directories(dir / "requests");
  fs::copy_file(test::example("models/sawyer_3dof_elastic.yaml"),
                dir / "models/sawyer_3dof_elastic.yaml", fs::copy_options::overwrite_existing);
  std::string urdf = read_text_file(test::example("models/urdf/sawyer.urdf"));
  std::ofstream(dir / "models/urdf/sawyer.urdf") << urdf;
  fs::copy_file(test::example("requests/sawyer_rigid.yaml"), dir / "requests/r.yaml",
                fs::copy_options::overwrite_existing);
  const std::string req = (dir / "requests/r.yaml").string();
  const RequestParts a = request_parts(Field::load_file(req));
  EXPECT_NE(a.model_yaml.find("urdf_xml"), std::string::npos);
  fs::remove(dir / "models/urdf/sawyer.urdf");  // the server has no file
  const Request r = parse_request_parts(a, "<dds request>");
  EXPECT_EQ(r.model->type(), "spatial_arm");
  urdf.replace(urdf.find("<mass value=\"5.3213\"/>"), 22, "<mass value=\"5.4213\"/>");
  std::ofstream(dir / "models/urdf/sawyer.urdf") << urdf;
  const RequestParts b = request_parts(Field::load_file(req));
  EXPECT_NE(canonical_text(a), canonical_text(b));
}

// joint_pd: the inputs are motor-position commands; the torque the base model gets is
// kp (q_c − q_M) − kd q̇_M on each motor coordinate.
TEST(SpatialArm, JointPdTurnsTheInputsIntoMotorPositionCommands) {
  auto pd = test::example_model("sawyer_3dof_pd");
  auto base = test::example_model("sawyer_3dof_elastic");
  ASSERT_EQ(pd->nq(), base->nq());
  EXPECT_EQ(pd->input_units()[1], "rad");
  const Vec q = pd->initial_q() + 0.1 * Vec::Random(pd->nq()), v = Vec::Random(pd->nq()),
            a = Vec::Random(pd->nq());
  Vec qc(3);
  qc << 0.1, -0.5, 1.2;
  const double kp[3] = {400, 400, 150}, kd[3] = {20, 20, 6};
  const int motor[3] = {1, 3, 5};
  Vec tau(3);
  for (int i = 0; i < 3; ++i) tau[i] = kp[i] * (qc[i] - q[motor[i]]) - kd[i] * v[motor[i]];
  EXPECT_LT(
      (pd->residual(0.0, q, v, a, qc) - base->residual(0.0, q, v, a, tau)).cwiseAbs().maxCoeff(),
      1e-12);
}

// A prismatic joint: the cart-pole (cart along x, pole about y, its centre of mass l below the
// pivot), and the pole frame's orientation as rotation-matrix entries.
TEST(SpatialArm, CartPoleResidualIsTheClosedForm) {
  auto m = urdf_model("cartpole", R"(<robot name="cartpole">
  <link name="world"/>
  <link name="cart"><inertial><mass value="3.0"/>
    <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
  <link name="pole"><inertial><origin xyz="0 0 -0.5"/><mass value="0.8"/>
    <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.001"/></inertial></link>
  <joint name="x" type="prismatic"><parent link="world"/><child link="cart"/><axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" effort="100" velocity="5"/></joint>
  <joint name="theta" type="continuous"><parent link="cart"/><child link="pole"/><axis xyz="0 1 0"/></joint>
</robot>)",
                      R"(type: spatial_arm
urdf: arm.urdf
end_effector: pole
gravity: 9.81
joints: {x: {type: rigid}, theta: {type: rigid}}
sensors:
  - {name: pole_sin, kind: rotation, link: pole, entry: [0, 2]}
  - {name: pole_cos, kind: rotation, link: pole, entry: [2, 2]}
  - {name: bob_x, kind: point_x, link: pole, at: [0, 0, -0.5]}
)");
  EXPECT_EQ(m->coordinate_units()[0], "m");
  EXPECT_EQ(m->inputs()[0], "F_x");
  const double M = 3.0, mp = 0.8, l = 0.5, I = 0.02, g = 9.81;
  for (double th : {-0.7, 0.2, 1.9}) {
    Vec q(2), v(2), a(2), u(2);
    q << 0.3, th;
    v << -0.4, 1.1;
    a << 0.9, -2.0;
    u << 1.5, -0.3;
    const double s = std::sin(th), c = std::cos(th);
    const Vec r = m->residual(0.0, q, v, a, u);
    EXPECT_NEAR(r[0], (M + mp) * a[0] - mp * l * c * a[1] + mp * l * s * v[1] * v[1] - u[0], 1e-12);
    EXPECT_NEAR(r[1], (I + mp * l * l) * a[1] - mp * l * c * a[0] + mp * g * l * s - u[1], 1e-12);
    const Vec y = m->outputs(q, v, a);
    EXPECT_NEAR(y[0], s, 1e-15);
    EXPECT_NEAR(y[1], c, 1e-15);
    EXPECT_NEAR(y[2], 0.3 - l * s, 1e-15);
    // The composite-rigid-body mass matrix (a prismatic and a revolute joint) in closed form.
    const Mat Mq = m->mass_matrix(q);
    EXPECT_NEAR(Mq(0, 0), M + mp, 1e-12);
    EXPECT_NEAR(Mq(0, 1), -mp * l * c, 1e-12);
    EXPECT_NEAR(Mq(1, 0), -mp * l * c, 1e-12);
    EXPECT_NEAR(Mq(1, 1), I + mp * l * l, 1e-12);
  }
  test::expect_contains(test::error_of([] {
                          urdf_model("cartpole_bad", kPendulumUrdf,
                                     "type: spatial_arm\nurdf: arm.urdf\nend_effector: rod\n"
                                     "joints: {hinge: {type: rigid}}\nsensors:\n"
                                     "  - {name: r, kind: rotation, link: rod, entry: [0, 3]}\n");
                        }),
                        {"entry", "[row, column]"});
}

// The spherical double pendulum: two gimbals in series (z then y, twice), a point mass below
// each. Lagrange's equations from an independent description — the masses' positions written
// with their own rotation matrices, M(q) = Σ m JᵀJ with J by complex steps (exact to rounding),
// Ṁ v and ∂(½ vᵀMv)/∂q by central differences of M, ∂V/∂q by complex steps — against the
// Newton–Euler residual.
TEST(SpatialArm, SphericalDoublePendulumSatisfiesLagrangesEquations) {
  const double m1 = 1.2, m2 = 0.7, l1 = 0.6, l2 = 0.45, g = 9.81;
  auto model =
      urdf_model("spherical2", R"(<robot name="spherical2">
  <link name="world"/><link name="g1"/><link name="g2"/>
  <link name="b1"><inertial><origin xyz="0 0 -0.6"/><mass value="1.2"/>
    <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
  <link name="b2"><inertial><origin xyz="0 0 -0.45"/><mass value="0.7"/>
    <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
  <joint name="phi1" type="continuous"><parent link="world"/><child link="g1"/><axis xyz="0 0 1"/></joint>
  <joint name="theta1" type="continuous"><parent link="g1"/><child link="b1"/><axis xyz="0 1 0"/></joint>
  <joint name="phi2" type="continuous"><origin xyz="0 0 -0.6"/><parent link="b1"/><child link="g2"/><axis xyz="0 0 1"/></joint>
  <joint name="theta2" type="continuous"><parent link="g2"/><child link="b2"/><axis xyz="0 1 0"/></joint>
</robot>)",
                 "type: spatial_arm\nurdf: arm.urdf\nend_effector: b2\ngravity: 9.81\n"
                 "joints: {phi1: {type: rigid}, theta1: {type: rigid}, phi2: {type: rigid}, "
                 "theta2: {type: rigid}}\n");
  using C = std::complex<double>;
  using M3c = Eigen::Matrix<C, 3, 3>;
  using V3c = Eigen::Matrix<C, 3, 1>;
  auto Rz = [](C a) {
    M3c R;
    R << std::cos(a), -std::sin(a), 0, std::sin(a), std::cos(a), 0, 0, 0, 1;
    return R;
  };
  auto Ry = [](C a) {
    M3c R;
    R << std::cos(a), 0, std::sin(a), 0, 1, 0, -std::sin(a), 0, std::cos(a);
    return R;
  };
  // The two masses' positions (stacked) at q.
  auto positions = [&](const Eigen::Matrix<C, 4, 1>& q) {
    const M3c R1 = Rz(q[0]) * Ry(q[1]), R2 = R1 * Rz(q[2]) * Ry(q[3]);
    const V3c p1 = R1 * V3c(0, 0, -l1), p2 = p1 + R2 * V3c(0, 0, -l2);
    Eigen::Matrix<C, 6, 1> p;
    p << p1, p2;
    return p;
  };
  const double hc = 1e-30;
  auto jacobian = [&](const Vec& q) {
    Mat J(6, 4);
    for (int j = 0; j < 4; ++j) {
      Eigen::Matrix<C, 4, 1> qc = q.cast<C>();
      qc[j] += C(0, hc);
      J.col(j) = positions(qc).imag() / hc;
    }
    return J;
  };
  const Eigen::Matrix<double, 6, 6> W =
      (Eigen::Matrix<double, 6, 1>() << m1, m1, m1, m2, m2, m2).finished().asDiagonal();
  auto mass = [&](const Vec& q) -> Mat {
    const Mat J = jacobian(q);
    return J.transpose() * W * J;
  };
  for (int trial = 0; trial < 3; ++trial) {
    Vec q(4), v(4), a(4);
    q << 0.3 + trial, 0.7, -0.4 * trial, 1.1;
    v << 0.8, -0.5, 1.3, 0.4;
    a << -0.6, 0.9, 0.2, -1.4;
    const Mat M = mass(q);
    const double h = 1e-6;
    Mat Mdot = Mat::Zero(4, 4);
    Vec dT = Vec::Zero(4);
    for (int j = 0; j < 4; ++j) {
      Vec qp = q, qm = q;
      qp[j] += h;
      qm[j] -= h;
      const Mat dM = (mass(qp) - mass(qm)) / (2 * h);
      Mdot += dM * v[j];
      dT[j] = 0.5 * v.dot(dM * v);
    }
    // ∂V/∂q, V = g (m1 z1 + m2 z2), by the same complex steps.
    const Mat J = jacobian(q);
    const Vec dV = g * (m1 * J.row(2) + m2 * J.row(5)).transpose();
    const Vec lagrange = M * a + Mdot * v - dT + dV;
    const Vec r = model->residual(0.0, q, v, a, Vec::Zero(4));
    EXPECT_LT((r - lagrange).cwiseAbs().maxCoeff(),
              1e-8 * std::max(1.0, lagrange.cwiseAbs().maxCoeff()))
        << "Newton-Euler " << r.transpose() << "\nLagrange     " << lagrange.transpose();
    EXPECT_LT((model->mass_matrix(q) - M).cwiseAbs().maxCoeff(), 1e-12);
  }
}

// What diagnose --apply writes: every physical parameter of the spatial arm and of the planar
// multibody model set by name in the model file at its path, read back with that value (and
// with_parameters gives the same model).
TEST(SpatialArm, ParametersAreWrittenAtTheirPlacesInTheModelFile) {
  for (const char* name : {"sawyer_3dof_elastic", "lambda_model2"}) {
    const std::string file = test::example(std::string("models/") + name + ".yaml");
    auto model = load_model_file(file);
    const std::vector<ModelParameter> params = model->parameters();
    ASSERT_GT(params.size(), 5u) << name;
    std::vector<std::pair<std::string, double>> set;
    for (const ModelParameter& p : params) set.emplace_back(p.name, 1.1 * p.value + 1e-3);
    const std::string text = model_file_with(YAML::LoadFile(file), *model, {}, set);
    // Written to a directory of its own with the URDF beside it, as in examples/models/.
    const fs::path dir = fs::temp_directory_path() / "flexinv_spatial_written";
    fs::create_directories(dir / "urdf");
    fs::copy_file(test::example("models/urdf/sawyer.urdf"), dir / "urdf/sawyer.urdf",
                  fs::copy_options::overwrite_existing);
    const std::string out = (dir / "written.yaml").string();
    std::ofstream(out) << text;
    auto back = load_model_file(out);
    const auto same = model->with_parameters(set);
    const std::vector<ModelParameter> read = back->parameters();
    ASSERT_EQ(read.size(), params.size()) << name;
    for (size_t i = 0; i < params.size(); ++i)
      EXPECT_NEAR(read[i].value, 1.1 * params[i].value + 1e-3, 1e-9 * (1 + params[i].value))
          << name << " " << params[i].name << " at " << params[i].path;
    const Vec q = back->initial_q(), v = Vec::Constant(back->nq(), 0.1),
              a = Vec::Constant(back->nq(), -0.2), u = Vec::Constant(back->nu(), 0.3);
    EXPECT_LT(
        (back->residual(0.0, q, v, a, u) - same->residual(0.0, q, v, a, u)).cwiseAbs().maxCoeff(),
        1e-9)
        << name;
  }
}

}  // namespace
}  // namespace flexinv
