// Rigid-body inversion: closed forms, replay on the rigid model, and the rejections that must be
// reported (outside the workspace, singular configuration).
#include <gtest/gtest.h>

#include "problems/errors.hpp"
#include "problems/flexible_link.hpp"
#include "problems/request.hpp"
#include "solvers/inversion/invert.hpp"
#include "solvers/inversion/method_rigid.hpp"
#include "test_support.hpp"

using namespace flexinv;

using test::inversion_error;
using test::request_text;

TEST(Rigid, TwoLinkFlexibleJointArmReplaysToOneNanometre) {
  Request req = load_request_file(test::example("requests/spong_rigid.yaml"));
  InversionResult r = invert(req);
  ASSERT_TRUE(r.summary.usable()) << r.summary.message;
  EXPECT_LT(r.summary.residual_max, 1e-10);
  EXPECT_LT(r.summary.path_error_max, 1e-11);
  EXPECT_GE(r.summary.replay_error_max, 0.0);
  EXPECT_LT(r.summary.replay_error_max, 1e-8);
  // Spring deflections are zero in a rigid inversion, motors follow links through the gear.
  const Model& m = *req.model;
  int s1 = m.sensor_index("tau_s1");
  EXPECT_LT(r.trajectory.y.col(s1).cwiseAbs().maxCoeff(), 1e-12);
  // Gravity torque at rest in the final pose: the static holding torque of two uniform rods.
  const Eigen::Index last = r.trajectory.samples() - 1;
  const double q1 = r.trajectory.q(last, 0), q2 = r.trajectory.q(last, 2);
  const double g = 9.81, tau2 = 1.0 * g * 0.5 * std::cos(q1 + q2);
  const double tau1 =
      1.0 * g * 0.5 * std::cos(q1) + 1.0 * g * (std::cos(q1) + 0.5 * std::cos(q1 + q2));
  EXPECT_NEAR(r.trajectory.u(last, 1), tau2, 1e-9);
  EXPECT_NEAR(r.trajectory.u(last, 0), tau1, 1e-9);
}

TEST(Rigid, SingleLinkTorqueIsTotalInertiaTimesAcceleration) {
  Request req = load_request_file(test::example("requests/temsrad_rigid.yaml"));
  InversionResult r = invert(req);
  ASSERT_TRUE(r.summary.usable());
  auto& link = dynamic_cast<const FlexibleLink&>(*req.model);
  Mat Y;
  for (Eigen::Index k = 0; k < r.trajectory.samples(); k += 37) {
    req.path->eval(r.trajectory.t[k], 2, Y);
    EXPECT_NEAR(r.trajectory.u(k, 0), link.rigid_inertia() * Y(0, 2), 1e-12);
  }
  // Pre-actuation: at rest before t = 0, so no input.
  EXPECT_EQ(r.trajectory.t[0], -0.5);
  EXPECT_NEAR(r.trajectory.u(0, 0), 0.0, 1e-15);
  EXPECT_LT(r.summary.replay_error_max, 1e-9);
}

TEST(Rigid, SpringChainForceIsTotalMassTimesAcceleration) {
  Request req = request_text(R"(
model: ../models/chain3.yaml
method: rigid
output: p3
path: {type: rest_to_rest, start: [0], end: [0.2], duration: 1.5}
sample_rate: 200
)");
  InversionResult r = invert(req);
  Mat Y;
  for (Eigen::Index k = 0; k < r.trajectory.samples(); ++k) {
    req.path->eval(r.trajectory.t[k], 2, Y);
    EXPECT_NEAR(r.trajectory.u(k, 0), 3.0 * Y(0, 2), 1e-12);
  }
}

TEST(Rigid, PathOutsideTheWorkspaceIsRejectedWithTheTime) {
  Request req = request_text(R"(
model: ../models/spong_2link.yaml
method: rigid
output: [x_tip, y_tip]
path: {type: rest_to_rest, start: [1.5, 0.2], end: [2.5, 0.2], duration: 1.0}
sample_rate: 100
)");
  const std::string msg = inversion_error<InfeasibleError>(req);
  EXPECT_NE(msg.find("path leaves the workspace at t = "), std::string::npos) << msg;
  // The reach is 2 m: |(x, 0.2)| = 2 at x = 1.99; the failure must come after the start.
  EXPECT_EQ(msg.find("at t = 0 s"), std::string::npos) << msg;
}

TEST(Rigid, SingularConfigurationIsRejected) {
  // Straight down the elbow's singular line: the tip at distance 2 m = fully stretched.
  Request req = request_text(R"(
model: ../models/spong_2link.yaml
method: rigid
output: [x_tip, y_tip]
path: {type: rest_to_rest, start: [1.5, 0.2], end: [1.98256, 0.26434], duration: 1.0}
sample_rate: 1000
)");
  // Either the conditioning test fires on the way in, or Newton ends on the stretched arm:
  // both messages must say it is the singular configuration.
  const std::string msg = inversion_error<InfeasibleError>(req);
  EXPECT_NE(msg.find("singular configuration"), std::string::npos) << msg;
}

TEST(Rigid, FlexibleTwoLinkCircle) {
  Request req = load_request_file(test::example("requests/flexible_2link_circle.yaml"));
  InversionResult r = invert(req);
  ASSERT_TRUE(r.summary.usable()) << r.summary.message;
  EXPECT_LT(r.summary.replay_error_max, 1e-8);
  // the tip stays on the circle
  const Model& m = *req.model;
  const int ix = m.sensor_index("x_tip"), iy = m.sensor_index("y_tip");
  for (Eigen::Index k = 0; k < r.trajectory.samples(); ++k) {
    const double dx = r.trajectory.y(k, ix) - 0.6, dy = r.trajectory.y(k, iy) - 0.35;
    EXPECT_NEAR(std::hypot(dx, dy), 0.1, 1e-11);
  }
}
