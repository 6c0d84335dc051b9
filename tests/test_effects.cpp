// Effects in model files: Jacobians against finite differences, closed forms of each effect in
// simulation, the input effects around inversion, and the errors for bad effect entries.
#include <gtest/gtest.h>

#include <set>

#include <cmath>

#include "problems/effects.hpp"
#include "problems/effects/effect.hpp"
#include "problems/flexible_link.hpp"
#include "problems/model_io.hpp"
#include "problems/serial_arm.hpp"
#include "solvers/identification/validate.hpp"
#include "solvers/numerics/savitzky_golay.hpp"
#include "solvers/simulation/simulate.hpp"
#include "test_support.hpp"

using namespace flexinv;
using test::error_of;
using test::expect_contains;

namespace {

std::string temsrad_with(const std::string& effects) {
  std::string y = read_text_file(test::example("models/temsrad_arm.yaml"));
  const size_t i = y.find("effects: []");
  return y.substr(0, i) + "effects:\n" + effects + y.substr(i + std::string("effects: []").size());
}

std::shared_ptr<Model> temsrad(const std::string& effects) {
  return load_model_text(temsrad_with(effects), "<temsrad>");
}

/// A rest-to-rest request of 0.5 rad in 1 s on `model` (the TEMSRAD link with some effects).
Request link_request(const std::string& method, const std::string& output,
                     std::shared_ptr<const Model> model, const std::string& extra = "") {
  Request r = test::request_text(
      "model: ../models/temsrad_arm.yaml\nmethod: " + method + "\noutput: " + output +
      "\npath: {type: rest_to_rest, start: [0.0], end: [0.5], duration: 1.0, order: 9}\n" + extra);
  r.model = std::move(model);
  return r;
}

using test::fd_error;

void check_jacobians(const Model& m) {
  const int n = m.nq();
  Vec q(n), v(n), a(n), u(m.nu());
  for (int i = 0; i < n; ++i) {
    q[i] = 0.01 * std::sin(1.0 + i);
    v[i] = 0.2 * std::cos(2.0 + i);  // friction away from its steep dead zone, and through it
    a[i] = 0.5 * std::sin(3.0 + i);
  }
  u.setConstant(0.3);
  Mat Jq, Jv, Ja, Ju;
  m.residual_jacobians(0.1, q, v, a, u, &Jq, &Jv, &Ja, &Ju);
  EXPECT_LT(fd_error(
                Jq, [&](const Vec& x) { return m.residual(0.1, x, v, a, u); }, q),
            1e-7);
  EXPECT_LT(fd_error(
                Jv, [&](const Vec& x) { return m.residual(0.1, q, x, a, u); }, v),
            1e-7);
  EXPECT_LT(fd_error(
                Ja, [&](const Vec& x) { return m.residual(0.1, q, v, x, u); }, a),
            1e-7);
  EXPECT_LT(fd_error(
                Ju, [&](const Vec& x) { return m.residual(0.1, q, v, a, x); }, u),
            1e-7);
  EXPECT_LT((Ja - m.mass_matrix(q)).cwiseAbs().maxCoeff(), 1e-12 * Ja.cwiseAbs().maxCoeff());
  EXPECT_NEAR(0.5 * v.dot(Ja * v), m.kinetic_energy(q, v), 1e-12);
  Mat Yq, Yv, Ya;
  m.output_jacobians(q, v, a, &Yq, &Yv, &Ya);
  EXPECT_LT(fd_error(
                Yq, [&](const Vec& x) { return m.outputs(x, v, a); }, q),
            1e-7);
}

// Hub held still by nothing: a constant input from rest, simulated to t_end; returns the result.
SimulationResult run(const Model& m, double u, double t_end, int samples = 201) {
  Vec t = Vec::LinSpaced(samples, 0.0, t_end);
  return simulate(
      m, [u](double, double* out) { out[0] = u; }, m.initial_q(), m.initial_v(), t);
}

}  // namespace

TEST(Effects, JacobiansOfEveryEffectAgainstFiniteDifferences) {
  auto m = temsrad(R"(  - {type: coulomb_friction, tau_c: 0.0055, tau_s: 0.065, dv: 0.05}
  - {type: viscous_friction, b: 0.002}
  - {type: motor_electrical, R: 2.6, L: 0.18e-3, k_t: 0.6, k_e: 0.6}
  - {type: extra_mode, frequency: 31, zeta: 0.02, gains: {eps_base: 12, a_tip: 3}}
  - {type: amplitude_dependent_stiffness, kappa: 600}
  - {type: sensor_offset, sensor: eps_mid, offset: 1e-5}
  - {type: sensor_gain, sensor: eps_mid, gain: 0.8}
)");
  ASSERT_EQ(m->nq(), 4 + 2);  // hub + 3 modes, a charge and the extra mode
  EXPECT_EQ(m->input_units()[0], "V");
  check_jacobians(*m);
  // Friction on each joint of a serial arm: on the motor coordinate each input drives.
  std::string spong = read_text_file(test::example("models/spong_2link.yaml"));
  spong +=
      "\neffects:\n  - {type: coulomb_friction, input: tau1, tau_c: 0.1, dv: 0.05}\n"
      "  - {type: viscous_friction, input: tau2, b: 0.01}\n"
      "  - {type: motor_electrical, input: tau2, R: 1.6, L: 1e-3, k_t: 0.26, k_e: 0.26}\n"
      "  - {type: amplitude_dependent_stiffness, input: tau1, kappa: 50}\n";
  auto arm = load_model_text(spong, "<spong>");
  check_jacobians(*arm);
  // Backlash: a motor coordinate behind the gap; Jacobians inside the gap and in contact.
  auto gap = temsrad("  - {type: backlash, width: 0.004, J_motor: 0.0008}\n");
  ASSERT_EQ(gap->nq(), 5);
  check_jacobians(*gap);  // the test state puts the motor 0.01·sin(5) rad from the hub: in contact
  // Joint position controllers around the motors: the inputs become position commands.
  auto pd = load_model_text(read_text_file(test::example("models/spong_2link.yaml")) +
                                "\neffects:\n  - {type: joint_pd, input: tau1, kp: 300, kd: 4}\n"
                                "  - {type: joint_pd, input: tau2, kp: 100, kd: 1}\n",
                            "<spong pd>");
  EXPECT_EQ(pd->input_units()[0], "rad");
  check_jacobians(*pd);
  // Every registered effect that changes the equations is among the ones checked here.
  std::set<std::string> covered;
  for (const Model* x : {m.get(), arm.get(), gap.get(), pd.get()})
    for (const EffectSpec& e : x->effect_list()) covered.insert(e.type);
  for (const std::string& t : effect_types())
    if (!find_effect_type(t)->on_input_signal())
      EXPECT_TRUE(covered.count(t)) << t << " has no Jacobian check";
}

TEST(Effects, ViscousFrictionGivesTheTerminalVelocity) {
  // J ω̇ = τ − b ω: the hub (beam rigid-body mode) reaches ω = τ/b.
  auto m = temsrad("  - {type: viscous_friction, b: 0.02}\n");
  auto r = run(*m, 0.01, 20.0);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_NEAR(r.v(r.v.rows() - 1, 0), 0.01 / 0.02, 1e-4);
}

TEST(Effects, CoulombFrictionHoldsATorqueBelowBreakaway) {
  // τ = 0.004 < τ_c: the smooth law lets the hub creep at the velocity where F(ω) = τ only.
  auto m = temsrad("  - {type: coulomb_friction, tau_c: 0.0055, tau_s: 0.0065, dv: 0.001}\n");
  auto r = run(*m, 0.004, 2.0);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_LT(std::abs(r.v(r.v.rows() - 1, 0)), 1e-3);
  // Above it the angular momentum about the hub grows at τ − τ_c (on a stiff beam, whose hub
  // does not ring back through the dead zone).
  std::string stiff =
      temsrad_with("  - {type: coulomb_friction, tau_c: 0.0055, tau_s: 0.0065, dv: 0.001}\n");
  stiff.replace(stiff.find("E: 6.4081e9"), 11, "E: 6.4081e13");
  m = load_model_text(stiff, "<stiff>");
  auto fast = run(*m, 0.05, 1.0);
  ASSERT_TRUE(fast.ok) << fast.message;
  const Vec v_end = fast.v.row(fast.v.rows() - 1).transpose();
  const Vec q_end = fast.q.row(fast.q.rows() - 1).transpose();
  Mat D;  // p_θ + (D q)_θ is the integral of the external torques
  m->residual_jacobians(0, q_end, v_end, Vec::Zero(m->nq()), Vec::Zero(1), nullptr, &D, nullptr,
                        nullptr);
  D(0, 0) = 0;  // friction's own slope is not a damper of the structure
  const double h = m->mass_matrix(m->initial_q()).row(0).dot(v_end) + D.row(0).dot(q_end);
  EXPECT_NEAR(h, (0.05 - 0.0055) * 1.0, 1e-5);
}

TEST(Effects, MotorElectricalReachesTheNoLoadSpeed) {
  // No load but the arm's inertia: the motor spins up until the back-EMF equals the voltage.
  auto m = temsrad("  - {type: motor_electrical, R: 2.6, L: 0.18e-3, k_t: 0.6, k_e: 0.6}\n");
  auto r = run(*m, 1.2, 5.0);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_NEAR(r.v(r.v.rows() - 1, 0), 1.2 / 0.6, 1e-3);
  // The mechanical time constant J R / (k_t k_e): 63 % of the speed after one of them (on a
  // stiff beam, whose hub does not ring against the link).
  std::string stiff =
      temsrad_with("  - {type: motor_electrical, R: 2.6, L: 0.18e-3, k_t: 0.6, k_e: 0.6}\n");
  stiff.replace(stiff.find("E: 6.4081e9"), 11, "E: 6.4081e13");
  auto ms = load_model_text(stiff, "<stiff>");
  const double tau = ms->mass_matrix(ms->initial_q())(0, 0) * 2.6 / 0.36;
  auto r2 = run(*ms, 1.2, tau, 2);
  ASSERT_TRUE(r2.ok) << r2.message;
  EXPECT_NEAR(r2.v(1, 0) / 2.0, 1 - std::exp(-1.0), 0.005);
}

TEST(Effects, ExtraModeRespondsStaticallyToAConstantTorque) {
  // η̈ + 2ζωη̇ + ω²η = g_u τ: η → g_u τ / ω², seen as gain · η in the sensor.
  auto m = temsrad(
      "  - {type: extra_mode, frequency: 31, zeta: 0.3, input_gain: 2, gains: {eps_base: 5}}\n"
      "  - {type: viscous_friction, b: 1}\n");
  auto bare = load_model_file(test::example("models/temsrad_arm.yaml"));
  auto r = run(*m, 0.01, 1.0);
  ASSERT_TRUE(r.ok) << r.message;
  const double w = 2 * M_PI * 31;
  const int eta = m->nq() - 1, s = m->sensor_index("eps_base");
  EXPECT_NEAR(r.q(r.q.rows() - 1, eta), 2 * 0.01 / (w * w), 1e-9);
  Vec q = r.q.row(r.q.rows() - 1).transpose(), v = r.v.row(r.v.rows() - 1).transpose(),
      a = r.a.row(r.a.rows() - 1).transpose();
  const double plain = bare->outputs(q.head(bare->nq()), v.head(bare->nq()), a.head(bare->nq()))(s);
  EXPECT_NEAR(r.y(r.y.rows() - 1, s) - plain, 5 * q(eta), 1e-15);
}

TEST(Effects, AmplitudeDependentStiffnessShiftsTheFrequencyWithAmplitude) {
  // Hardening: the free vibration of the first mode (hub driven, as validate does it) is faster
  // at larger amplitude; with κ w² = 0.2 the restoring force is 20 % stiffer at that deflection.
  auto lin = load_model_file(test::example("models/temsrad_arm.yaml"));
  auto hard = temsrad("  - {type: amplitude_dependent_stiffness, kappa: 2000}\n");
  const Vec z = Vec::Zero(hard->nq());
  Mat K0, K1;
  Vec q = z;
  q(1) = 0.01;  // first modal coordinate
  hard->residual_jacobians(0, z, z, z, Vec::Zero(1), &K0, nullptr, nullptr, nullptr);
  Mat Kl;
  lin->residual_jacobians(0, z, z, z, Vec::Zero(1), &Kl, nullptr, nullptr, nullptr);
  EXPECT_LT((K0 - Kl).norm(), 1e-12 * Kl.norm());  // no change at rest
  const Vec r0 = hard->residual(0, q, z, z, Vec::Zero(1)),
            rl = lin->residual(0, q, z, z, Vec::Zero(1));
  auto* link = dynamic_cast<const FlexibleLink*>(&bare_model(*hard));
  ASSERT_NE(link, nullptr);
  const double w = link->deflection_row(link->params().beam.L, 0)(0) * 0.01;
  EXPECT_NEAR(r0(1) / rl(1), 1 + 2000 * w * w, 1e-12);
}

TEST(Effects, DelayAndSaturationActOnTheInputSignal) {
  auto m =
      temsrad("  - {type: input_delay, d: 0.01}\n  - {type: actuator_saturation, limit: 0.2}\n");
  InputEffects ie = input_effects(m->effect_list(), *m);
  Vec t = Vec::LinSpaced(101, 0.0, 0.1);
  Mat u(101, 1);
  for (int i = 0; i < 101; ++i) u(i, 0) = 5 * t(i);  // ramp to 0.5
  Mat a = ie.apply(t, u);
  EXPECT_NEAR(a(50, 0), 5 * (0.05 - 0.01), 1e-12);
  EXPECT_NEAR(a(100, 0), 0.2, 1e-15);
  // Inversion: the command runs d ahead of the applied input, and a need beyond the limit is
  // reported with the input, the value and the time.
  Mat need = u * 0.3;  // peak 0.15 < 0.2
  Mat cmd = ie.invert(t, need, m->inputs());
  EXPECT_NEAR(cmd(50, 0), need(60, 0), 1e-12);
  std::string msg = error_of<InfeasibleError>([&] { ie.invert(t, u, m->inputs()); });
  expect_contains(msg, {"input tau", "0.5", "t = 0.1", "actuator_saturation limit ±0.2"});
}

TEST(Effects, AnInputGainScalesTheAppliedInputAfterTheLimitAndASensorGainItsSensor) {
  auto m = temsrad(
      "  - {type: actuator_saturation, limit: 0.2}\n  - {type: input_gain, gain: 1.25}\n"
      "  - {type: sensor_gain, sensor: eps_base, gain: 0.8}\n  - {type: sensor_offset, "
      "sensor: eps_base, offset: 1e-5}\n");
  InputEffects ie = input_effects(m->effect_list(), *m);
  Vec t = Vec::LinSpaced(101, 0.0, 0.1);
  Mat u(101, 1);
  for (int i = 0; i < 101; ++i) u(i, 0) = 5 * t(i);  // ramp to 0.5
  Mat a = ie.apply(t, u);
  EXPECT_NEAR(a(20, 0), 1.25 * 0.1, 1e-15);
  EXPECT_NEAR(a(100, 0), 1.25 * 0.2, 1e-15);  // the limit is on the command
  // Inversion: the command is the need / gain, checked against the limit.
  Mat need = u * 0.4;  // peak 0.2: command 0.16 < 0.2
  Mat cmd = ie.invert(t, need, m->inputs());
  EXPECT_NEAR(cmd(100, 0), 0.2 / 1.25, 1e-15);
  expect_contains(error_of<InfeasibleError>([&] { ie.invert(t, u, m->inputs()); }),
                  {"input tau", "needs 0.4", "actuator_saturation limit ±0.2"});
  // y = gain · y_mechanics + offset
  auto bare = temsrad("");
  Vec q = bare->initial_q();
  q(1) = 1e-3;
  const Vec z = Vec::Zero(m->nq());
  const int s = m->sensor_index("eps_base");
  EXPECT_NEAR(m->outputs(q, z, z)(s), 0.8 * bare->outputs(q, z, z)(s) + 1e-5, 1e-18);
}

TEST(Effects, InversionAppliesTheInputEffects) {
  // The rigid inversion of a path with a 20 ms delay gives the undelayed input, 20 ms earlier.
  const std::string opts = "sample_rate: 1000\noptions: {replay: false}\n";
  InversionResult plain = invert(link_request("rigid", "theta_hub", temsrad(""), opts));
  InversionResult delayed = invert(
      link_request("rigid", "theta_hub", temsrad("  - {type: input_delay, d: 0.02}\n"), opts));
  ASSERT_TRUE(delayed.summary.usable()) << delayed.summary.message;
  EXPECT_NEAR(delayed.trajectory.u(300, 0), plain.trajectory.u(320, 0), 1e-12);
  expect_contains(delayed.summary.message, {"input_delay"});
}

TEST(Effects, BadEntriesAreReportedWithFileFieldAndExpectation) {
  expect_contains(error_of([] { temsrad("  - {type: stiction, tau: 1}\n"); }),
                  {"effects[0].type", "stiction", "coulomb_friction"});
  expect_contains(error_of([] { temsrad("  - {type: viscous_friction}\n"); }), {"effects[0]", "b"});
  expect_contains(error_of([] { temsrad("  - {type: viscous_friction, input: volts, b: 1}\n"); }),
                  {"effects[0].input", "volts", "tau"});
  expect_contains(error_of([] { temsrad("  - {type: input_delay, d: -0.1}\n"); }),
                  {"effects[0].d", "-0.1"});
  expect_contains(error_of([] { temsrad("  - {type: sensor_offset, sensor: nope, offset: 1}\n"); }),
                  {"effects[0].sensor", "nope", "unknown sensor"});
  expect_contains(error_of([] { temsrad("  - {type: extra_mode, frequency: 30, zeta: 0.02}\n"); }),
                  {"effects[0]", "gains"});
  expect_contains(error_of([] { temsrad("  - {type: backlash, width: 0.001}\n"); }),
                  {"effects[0]", "J_motor"});
  expect_contains(error_of([] {
                    temsrad(
                        "  - {type: backlash, width: 0.001, J_motor: 1e-4}\n"
                        "  - {type: motor_electrical, R: 1, L: 1e-3, k_t: 1, k_e: 1}\n");
                  }),
                  {"effects[1].input", "one motor_electrical or backlash"});
}

TEST(Effects, MotorElectricalIsInvertedByTheDaeAndRefusedByRigid) {
  // Voltage input: the servo-constraint inversion gets one more relative degree and returns the
  // voltage; replaying it through the electrical model follows the path.
  auto m = temsrad("  - {type: motor_electrical, R: 2.6, L: 0.18e-3, k_t: 0.6, k_e: 0.6}\n");
  Request r = link_request("dae", "theta_hub", m, "sample_rate: 500\n");
  InversionResult res = invert(r);
  ASSERT_TRUE(res.summary.usable()) << res.summary.message;
  EXPECT_LT(res.summary.replay_error_max, 1e-8);
  // The voltage satisfies the armature equation along the trajectory: V = R i + L di/dt + k_e ω,
  // with the current the velocity of the charge coordinate.
  const Trajectory& tr = res.trajectory;
  const int c = m->nq() - 1;
  ASSERT_EQ(m->coordinates()[c], "charge_tau");
  for (Eigen::Index k = 100; k + 1 < tr.samples(); k += 50) {
    const double didt = (tr.v(k + 1, c) - tr.v(k - 1, c)) / (tr.t(k + 1) - tr.t(k - 1));
    const double V = 2.6 * tr.v(k, c) + 0.18e-3 * didt + 0.6 * tr.v(k, 0);
    EXPECT_NEAR(tr.u(k, 0), V, 1e-3 * tr.u.cwiseAbs().maxCoeff()) << "t = " << tr.t(k);
  }
  EXPECT_GT(tr.u.cwiseAbs().maxCoeff(), 0.1);
  r.method = "rigid";
  expect_contains(error_of([&] { invert(r); }), {"motor_electrical", "method dae"});
}

TEST(Effects, StableInversionWorksWithLinearEffectsAndNamesTheOthers) {
  // The tip of the link is non-minimum phase: bvp. Linear effects (viscous friction, an extra
  // mode, delay) are inverted and replayed; nonlinear ones and the armature charge are refused
  // with the effect named.
  Request r = link_request("bvp", "theta_tip", nullptr,
                           "pre_actuation: 0.5\npost_actuation: 0.5\nsample_rate: 500\n");
  r.model = temsrad(
      "  - {type: viscous_friction, b: 0.002}\n  - {type: extra_mode, frequency: 31, zeta: 0.02, "
      "gains: {eps_base: 12}}\n");
  InversionResult res = invert(r);
  ASSERT_TRUE(res.summary.usable()) << res.summary.message;
  EXPECT_LT(res.summary.replay_error_max, 1e-6);
  r.model = temsrad("  - {type: coulomb_friction, tau_c: 0.0055, dv: 0.05}\n");
  expect_contains(error_of<InfeasibleError>([&] { invert(r); }), {"nonlinear", "coulomb_friction"});
  r.model = temsrad("  - {type: motor_electrical, R: 2.6, L: 0.18e-3, k_t: 0.6, k_e: 0.6}\n");
  expect_contains(error_of<InfeasibleError>([&] { invert(r); }), {"motor_electrical", "charge"});
}

TEST(Effects, BacklashTransmitsNothingInsideTheGapAndTheFullTorqueOutside) {
  // A constant motor torque from rest: the motor crosses the half gap w/2 alone (J_m θ̈_m = τ),
  // then drives the hub; the rigid inversion closes the gap (motor and joint inertia together).
  auto m = temsrad("  - {type: backlash, width: 0.004, J_motor: 0.0008}\n");
  const int motor = m->nq() - 1;
  auto r = run(*m, 0.01, 0.005, 51);
  ASSERT_TRUE(r.ok) << r.message;
  // Crossing time of 0.002 rad at 0.01/0.0008 rad/s²: √(2·0.002·0.0008/0.01) = 17.9 ms > 5 ms.
  for (Eigen::Index k = 0; k < r.t.size(); ++k) {
    const double free = 0.5 * 0.01 / 0.0008 * r.t(k) * r.t(k);
    EXPECT_NEAR(r.q(k, motor), free, 2e-3 * free + 1e-12);  // the smoothed flanks: 0.2 %
    EXPECT_LT(std::abs(r.q(k, 0)), 1e-6);  // the smoothed flanks pass a trace of torque
  }
  auto later = run(*m, 0.01, 3.0);
  ASSERT_TRUE(later.ok) << later.message;
  const Eigen::Index e = later.t.size() - 1;
  EXPECT_NEAR(later.q(e, motor) - later.q(e, 0), 0.002, 1e-4);  // pressed against one flank
}

TEST(Effects, AmplitudeDependentStiffnessOfAnElasticJoint) {
  // Spong's joint spring k d becomes k d (1 + κ d²): the residual of the link coordinate at rest
  // with the motor turned by G·d changes by exactly −κ k d³.
  std::string y = read_text_file(test::example("models/spong_2link_horizontal.yaml"));
  auto bare = load_model_text(y, "<bare>");
  auto hard = load_model_text(
      y + "\neffects: [{type: amplitude_dependent_stiffness, input: tau1, kappa: 30}]\n", "<hard>");
  auto* arm = dynamic_cast<const SerialArm*>(&bare_model(*hard));
  ASSERT_NE(arm, nullptr);
  const auto& J = arm->params().joints[0];
  Vec q = hard->initial_q(), z = Vec::Zero(hard->nq()), u = Vec::Zero(hard->nu());
  const double d = 0.05;
  q(arm->motor_index(0)) = J.gear_ratio * (q(arm->theta_index(0)) + d);
  const Vec r1 = hard->residual(0, q, z, z, u), r0 = bare->residual(0, q, z, z, u);
  EXPECT_NEAR(r1(arm->theta_index(0)) - r0(arm->theta_index(0)), -30 * J.stiffness * d * d * d,
              1e-9 * J.stiffness);
  EXPECT_NEAR(r1(arm->motor_index(0)) - r0(arm->motor_index(0)),
              30 * J.stiffness * d * d * d / J.gear_ratio, 1e-9 * J.stiffness);
  expect_contains(
      error_of([&] {
        load_model_text(
            read_text_file(test::example("models/flexible_2link.yaml")) +
                "\neffects: [{type: amplitude_dependent_stiffness, input: tau1, kappa: 1}]\n",
            "<rigid joints>");
      }),
      {"effects[0].input", "elastic joint"});
}

TEST(Validate, AccelerationFilterIsWhatTheSecondDerivativeFilterDoesToAccelerations) {
  // SG2(x) = K(Δ²x / dt²) exactly (the kernel identity), and Δ²x / dt² = ẍ up to O(ω² dt²).
  const int n = 600;
  const double dt = 1e-3, w1 = 2 * M_PI * 3, w2 = 2 * M_PI * 25;
  Vec x(n), xdd(n), d2(n);
  for (int i = 0; i < n; ++i) {
    const double t = i * dt;
    x(i) = std::sin(w1 * t) + 0.3 * std::cos(w2 * t);
    xdd(i) = -w1 * w1 * std::sin(w1 * t) - 0.3 * w2 * w2 * std::cos(w2 * t);
  }
  for (int i = 1; i + 1 < n; ++i) d2(i) = (x(i - 1) - 2 * x(i) + x(i + 1)) / (dt * dt);
  for (int w : {11, 31}) {
    const Vec sg = savitzky_golay(x, dt, w, 2), exact = acceleration_filter(d2, w),
              approx = acceleration_filter(xdd, w);
    for (int i = w; i < n - w; ++i) {
      EXPECT_NEAR(exact(i), sg(i), 1e-9 * xdd.cwiseAbs().maxCoeff())
          << "window " << w << " i " << i;
      EXPECT_NEAR(approx(i), sg(i), std::pow(w2 * dt, 2) / 12 * xdd.cwiseAbs().maxCoeff());
    }
  }
}

TEST(Validate, TheMotorBehindABacklashIsRecoveredFromTheHubAngleAndTheCommand) {
  // A recording of the link with a gear gap (simulated with the model's stiff contact) under a
  // reversing torque: the comparison estimates the unmeasured motor from the hub angle and the
  // command, so the torque balance closes with the gap and does not without it (the nominal hub
  // inertia holding both).
  auto gap = temsrad("  - {type: backlash, width: 0.004, J_motor: 0.0008}\n");
  std::string lumped_text = read_text_file(test::example("models/temsrad_arm.yaml"));
  lumped_text.replace(lumped_text.find("J_hub: 0.0016"), 13, "J_hub: 0.0024");
  auto lumped = load_model_text(lumped_text, "<lumped>");
  const int motor = gap->nq() - 1;
  auto torque = [](double t) {
    return 0.02 * std::sin(2 * M_PI * 1.5 * t) + 0.008 * std::sin(2 * M_PI * 7 * t);
  };
  const Vec t = Vec::LinSpaced(3001, 0.0, 3.0);
  SimulationOptions so;
  so.max_step = 2e-4;
  auto r = simulate(
      *gap, [&](double s, double* u) { u[0] = torque(s); }, gap->initial_q(), gap->initial_v(), t,
      so);
  ASSERT_TRUE(r.ok) << r.message;
  Measurement data;
  data.origin = "<simulated>";
  data.t = t;
  data.u = r.u;
  data.sensor_index = {gap->sensor_index("theta_hub"), gap->sensor_index("eps_base")};
  data.y.resize(t.size(), 2);
  data.y.col(0) = r.y.col(data.sensor_index[0]);
  data.y.col(1) = r.y.col(data.sensor_index[1]);
  ValidateOptions vo;
  vo.input_hold = false;  // a smooth torque, not a held command
  // The impacts shake the hub faster than the default 31-sample smoothing follows (the flexible
  // coordinates it drives would lag them); this recording has no noise to smooth.
  vo.smoothing_window = 11;
  const DataComparison with = compare_to_measurement(*gap, data, vo);
  double worst = 0;
  for (Eigen::Index k = 100; k < t.size() - 100; ++k)
    worst = std::max(worst, std::abs(with.q(k, motor) - r.q(k, motor)));
  EXPECT_LT(worst, 0.2 * 0.002) << "motor estimate off by " << worst << " rad";
  auto torque_nrmse = [&](const Model& m) {
    const DataComparison c = compare_to_measurement(m, data, vo);
    for (const Channel& ch : c.channels)
      if (ch.kind == "torque_balance")
        return channel_error(c.t, ch.measured, ch.model, 0.1, 2.9).nrmse;
    ADD_FAILURE() << "no torque balance";
    return 0.0;
  };
  const double e_gap = torque_nrmse(*gap), e_lumped = torque_nrmse(*lumped);
  std::printf("torque balance NRMSE: with the gap %.4f, lumped %.4f\n", e_gap, e_lumped);
  EXPECT_LT(e_gap, 0.08);
  EXPECT_GT(e_lumped, 5 * e_gap);
}

TEST(Validate, ABacklashInFrontOfAnUnmeasuredJointIsAnErrorNamingTheInput) {
  // The gap sits at the motor of Spong's second elastic joint; the data hold the link angles
  // only, so the motor behind the gap cannot be estimated.
  auto m = load_model_text(
      read_text_file(test::example("models/spong_2link.yaml")) +
          "effects:\n  - {type: backlash, input: tau2, width: 0.004, J_motor: 1e-4}\n",
      "<spong>");
  Measurement data;
  data.origin = "run.csv";
  data.t = Vec::LinSpaced(200, 0.0, 0.199);
  data.u = Mat::Zero(200, 2);
  data.sensor_index = {m->sensor_index("q1"), m->sensor_index("q2")};
  data.y = Mat::Zero(200, 2);
  expect_contains(error_of([&] { compare_to_measurement(*m, data); }),
                  {"run.csv", "backlash of input 'tau2'", "no measured sensor reads directly"});
}

TEST(Validate, TheModelWithoutItsGapKeepsTheOtherEffects) {
  // The comparison of a model with backlash runs on the model without the gap; its friction must
  // still be known there (the torque balance applies the exact Karnopp law from the effect list).
  auto m = temsrad(
      "  - {type: backlash, width: 0.004, J_motor: 0.0008}\n"
      "  - {type: coulomb_friction, tau_c: 0.005, dv: 0.05}\n");
  auto reduced = dynamic_cast<const EffectModel&>(*m).without_backlash();
  EXPECT_EQ(reduced->nq(), m->nq() - 1);
  ASSERT_EQ(coulomb_frictions(*reduced).size(), 1u);
  EXPECT_DOUBLE_EQ(coulomb_frictions(*reduced)[0].tau_c, 0.005);
  EXPECT_TRUE(actuator_states(*reduced).empty());
}

// Effects as components: what EffectModel sums must not depend on the order of the file's list
// (components act by stage), and the generic spring of amplitude_dependent_stiffness must be the
// one each model declares.
TEST(Effects, TheOrderOfTheEffectListDoesNotChangeTheEquations) {
  const std::string spong = read_text_file(test::example("models/spong_2link_horizontal.yaml"));
  const std::string a = "  - {type: viscous_friction, input: tau1, b: 0.02}\n",
                    b = "  - {type: amplitude_dependent_stiffness, input: tau1, kappa: 30}\n",
                    c = "  - {type: coulomb_friction, input: tau1, tau_c: 0.01, dv: 0.05}\n";
  auto m1 = load_model_text(spong + "effects:\n" + a + b + c, "<1>");
  auto m2 = load_model_text(spong + "effects:\n" + b + c + a, "<2>");
  const int n = m1->nq();
  Vec q(n), v(n), acc(n), u(2);
  for (int i = 0; i < n; ++i) q[i] = 0.1 * (i + 1), v[i] = 0.3 - 0.1 * i, acc[i] = 0.2 * i;
  u << 0.4, -0.2;
  EXPECT_EQ(m1->residual(0, q, v, acc, u), m2->residual(0, q, v, acc, u));
  EXPECT_EQ(m1->elastic_energy(q), m2->elastic_energy(q));
}

TEST(Effects, StiffeningOfAJointSpringIsTheGradientOfItsEnergy) {
  // k d (1 + κ d²) on d = θ_m/G − θ: the added force is ∂/∂q of ¼ κ k d⁴ (exact for a joint).
  const std::string spong = read_text_file(test::example("models/spong_2link_horizontal.yaml"));
  auto bare = load_model_text(spong, "<bare>");
  auto hard = load_model_text(
      spong + "effects:\n  - {type: amplitude_dependent_stiffness, input: tau2, kappa: 40}\n",
      "<hard>");
  const int n = hard->nq();
  Vec q(n), z = Vec::Zero(n), u = Vec::Zero(2);
  for (int i = 0; i < n; ++i) q[i] = 0.05 * std::sin(1.0 + 2 * i);
  const Vec added = hard->residual(0, q, z, z, u) - bare->residual(0, q, z, z, u);
  Vec grad(n);
  for (int i = 0; i < n; ++i) {
    const double h = 1e-6;
    Vec qp = q, qm = q;
    qp[i] += h, qm[i] -= h;
    grad[i] = ((hard->elastic_energy(qp) - bare->elastic_energy(qp)) -
               (hard->elastic_energy(qm) - bare->elastic_energy(qm))) /
              (2 * h);
  }
  EXPECT_LT((added - grad).cwiseAbs().maxCoeff(),
            1e-7 * std::max(1.0, added.cwiseAbs().maxCoeff()));
  EXPECT_GT(added.cwiseAbs().maxCoeff(), 1e-3);  // the effect acts at this deflection
  // A rigid joint has no spring to stiffen: refused with the input named.
  expect_contains(error_of([&] {
                    load_model_text(read_text_file(test::example("models/flexible_2link.yaml")) +
                                        "effects:\n  - {type: amplitude_dependent_stiffness, "
                                        "input: tau1, kappa: 1}\n",
                                    "<f2>");
                  }),
                  {"effects[0]", "spring", "tau1"});
}

TEST(Effects, ParametersChangeThroughTheModelApi) {
  // ω ∝ √E for the beam on its hub: E × 4 doubles every flexible frequency; the effects stay.
  auto m = temsrad("  - {type: viscous_friction, b: 0.002}\n");
  auto stiff = m->with_parameters({{"E", 4 * 6.4081e9}});
  ASSERT_EQ(stiff->effect_list().size(), 1u);
  const auto& a = dynamic_cast<const FlexibleLink&>(bare_model(*m));
  const auto& b = dynamic_cast<const FlexibleLink&>(bare_model(*stiff));
  for (Eigen::Index i = 0; i < a.omega().size(); ++i)
    EXPECT_NEAR(b.omega()[i], 2 * a.omega()[i], 1e-9 * a.omega()[i]);
  expect_contains(error_of([&] { m->with_parameters({{"E", -1.0}}); }), {"E = -1", "> 0", "Pa"});
  expect_contains(error_of([&] {
                    m->with_parameters({{"Young", 1.0}});
                  }),
                  {"no parameter Young", "J_hub"});
  // A serial arm's joint stiffness by the name the model file uses.
  auto arm =
      load_model_text(read_text_file(test::example("models/spong_2link_horizontal.yaml")), "<arm>");
  auto soft = arm->with_parameters({{"joints[1].stiffness", 125.0}});
  const auto& sa = dynamic_cast<const SerialArm&>(*soft);
  EXPECT_EQ(sa.params().joints[1].stiffness, 125.0);
  EXPECT_EQ(sa.params().joints[0].stiffness, 500.0);
}

TEST(Model, PublicWrappersCheckTheirArgumentSizes) {
  auto m = temsrad("");  // nq = 4, nu = 1
  const Vec q = Vec::Zero(m->nq()), u = Vec::Zero(m->nu()), short_q = Vec::Zero(2);
  expect_contains(error_of<std::invalid_argument>([&] { m->residual(0, short_q, q, q, u); }),
                  {"Model::residual", "q has 2 entries", "expects 4"});
  expect_contains(error_of<std::invalid_argument>([&] { m->outputs(q, q, short_q); }),
                  {"Model::outputs", "a has 2 entries"});
  expect_contains(error_of<std::invalid_argument>([&] { m->accelerations(0, q, q, q); }),
                  {"Model::accelerations", "u has 4 entries", "expects 1"});
}

// The motor's circuit and its mechanics exchange power without making any: with k_t = k_e the
// back-EMF takes from the circuit k_e ω_M i, the torque gives the mechanics k_t i ω_M, ω_M the
// motor's speed. So ∫ V i dt = ΔT (link, rotor, ½ L i²) + ∫ R i² dt. Behind a gear (N = 10 here)
// the motor turns N times the joint: with the back-EMF from the joint's speed the motor gave the
// arm N times what the circuit paid (61.8 J out of nowhere in 1.5 s); for an elastic joint the
// motor coordinate itself.
TEST(Effects, AMotorsCircuitAndItsMechanicsExchangePowerWithoutMakingAny) {
  const std::string head = "type: serial_arm\ngravity: 0\nlinks:\n  - {length: 1.0, mass: 1.0}\n";
  const std::string rigid =
      "name: geared-rigid\n" + head +
      "joints:\n  - {type: rigid, motor_inertia: 1.0e-4, gear_ratio: 10}\ninputs: [V]\n"
      "effects:\n  - {type: motor_electrical, input: V, R: 2.0, L: 0.05, k_t: 0.6, k_e: 0.6}\n";
  const std::string elastic =
      "name: geared-elastic\n" + head +
      "joints:\n  - {type: elastic, stiffness: 500, motor_inertia: 2.0e-4, gear_ratio: 10}\n"
      "inputs: [V]\neffects:\n  - {type: motor_electrical, input: V, R: 1.6, L: 1e-3, k_t: "
      "0.26, k_e: 0.26}\n";
  for (const auto& [yaml, R] : {std::pair{rigid, 2.0}, std::pair{elastic, 1.6}}) {
    auto m = load_model_text(yaml, "<motor>");
    const int charge = m->nq() - 1;
    const Vec t = Vec::LinSpaced(3001, 0.0, 1.5);
    SimulationOptions so;
    so.rtol = 1e-11;
    so.atol = 1e-13;
    auto volts = [](double s) { return s < 0.8 ? 12.0 : -4.0; };
    auto r = simulate(
        *m, [&](double s, double* u) { u[0] = volts(s); }, m->initial_q(), m->initial_v(), t, so);
    ASSERT_TRUE(r.ok) << m->name() << ": " << r.message;
    // (the voltage steps at 0.8 s, a sample time: the trapezoid on either side of it)
    double paid = 0, lost = 0;
    for (Eigen::Index k = 0; k + 1 < t.size(); ++k) {
      const double h = t[k + 1] - t[k], i0 = r.v(k, charge), i1 = r.v(k + 1, charge);
      paid += h * volts(0.5 * (t[k] + t[k + 1])) * 0.5 * (i0 + i1);
      lost += h * R * 0.5 * (i0 * i0 + i1 * i1);
    }
    auto energy = [&](Eigen::Index k) {
      const Vec q = r.q.row(k).transpose(), v = r.v.row(k).transpose();
      return m->kinetic_energy(q, v) + m->potential_energy(q);
    };
    const double gained = energy(t.size() - 1) - energy(0);
    EXPECT_GT(paid, 1.0) << m->name();
    EXPECT_NEAR(gained + lost, paid, 2e-3 * paid)
        << m->name() << ": gained " << gained << " J, lost " << lost << " J in R, paid " << paid
        << " J";
  }
}
