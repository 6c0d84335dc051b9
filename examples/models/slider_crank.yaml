# A slider-crank: crank 0.1 m (driven), connecting rod 0.3 m, slider on the x axis. With a light
# rod the crank torque has a closed form (tests/test_multibody.cpp):
#   s(θ) = r cos θ + √(l² − r² sin² θ),   τ = J θ̈ + m s̈ s'(θ).
name: slider_crank
type: planar_multibody
gravity: 0
bodies:
  - {name: crank, mass: 0.3, com: [0, 0], inertia: 2.0e-3}
  - {name: rod, mass: 1.0e-9, com: [0.15, 0], inertia: 0}
  - {name: slider, mass: 1.5, inertia: 1.0e-4}
joints:
  - {name: theta, type: revolute, parent: ground, at: [0, 0], child: crank, active: true, initial: 0.4}
  - {name: phi, type: revolute, parent: crank, at: [0.1, 0], child: rod, initial: -0.5}
  - {name: s, type: prismatic, parent: ground, at: [0, 0], child: slider, initial: 0.38}
loops:
  - {name: pin, a: {body: rod, at: [0.3, 0]}, b: {body: slider, at: [0, 0]}}
inputs: [tau]
sensors:
  - {name: slider_position, kind: joint_position, joint: s}
  - {name: slider_velocity, kind: joint_velocity, joint: s}
  - {name: slider_acceleration, kind: joint_acceleration, joint: s}
