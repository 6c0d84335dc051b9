// Models shared by the tests: the shipped examples plus variants built in code.
#pragma once

#include <memory>
#include <string>

#include "problems/model.hpp"
#include "problems/model_io.hpp"

namespace flexinv::test {

inline std::string example(const std::string& rel) {
  return std::string(FLEXINV_SOURCE_DIR) + "/examples/" + rel;
}
inline std::shared_ptr<Model> example_model(const std::string& name) {
  return load_model_file(example("models/" + name + ".yaml"));
}

/// A 2-link arm with a flexible first link, an elastic second joint, a payload and gravity:
/// every term of the serial-arm model is active.
inline std::shared_ptr<Model> mixed_arm(double gravity = 9.81, double damping = 1.0) {
  std::string y = R"(
name: mixed
type: serial_arm
gravity: )" + std::to_string(gravity) +
                  R"(
links:
  - {length: 0.6, flexible: {E: 70e9, I: 2e-11, rho: 0.2, modes: 2, zeta: )" +
                  std::to_string(0.02 * damping) + R"(, h: 0.002}}
  - {length: 0.4, mass: 0.5, com: 0.25, inertia: 0.01}
joints:
  - {type: rigid, motor_inertia: 1e-5, gear_ratio: 30, motor_viscous: )" +
                  std::to_string(1e-5 * damping) + R"(}
  - {type: elastic, stiffness: 80, damping: )" +
                  std::to_string(0.05 * damping) +
                  R"(, motor_inertia: 2e-5, gear_ratio: 20, mass: 0.2, motor_viscous: )" +
                  std::to_string(1e-5 * damping) + R"(}
payload: {mass: 0.15, inertia: 1e-4}
sensors:
  - {name: x_tip, kind: tip_x}
  - {name: y_tip, kind: tip_y}
  - {name: phi_tip, kind: tip_angle}
  - {name: w1, kind: link_deflection, link: 1}
  - {name: eps1, kind: strain, link: 1, x: 0.05}
  - {name: tau_s2, kind: spring_torque, joint: 2}
  - {name: dq2, kind: joint_velocity, joint: 2}
initial: {theta1: 0.3, theta2: 0.9}
)";
  return load_model_text(y, "<mixed arm>");
}

}  // namespace flexinv::test
