# A crank-rocker four-bar linkage (Grashof: 0.1 + 0.35 < 0.3 + 0.3), vertical, with gravity:
# the exact test of the loop machinery (tests/test_multibody.cpp checks the rocker angle against
# the closed-form circle intersection, and energy conservation of the free motion).
#   ground pivots A = (0, 0) and D = (0.3, 0); crank AB 0.1 m (driven), coupler BC 0.35 m,
#   rocker DC 0.3 m; the loop closes the coupler's end on the rocker's end.
name: four_bar
type: planar_multibody
gravity: 9.81
bodies:
  - {name: crank,   mass: 0.2, com: [0.05, 0], inertia: 1.7e-4}
  - {name: coupler, mass: 0.5, com: [0.175, 0], inertia: 5.1e-3}
  - {name: rocker,  mass: 0.4, com: [0.15, 0], inertia: 3.0e-3}
joints:
  - {name: theta, type: revolute, parent: ground, at: [0, 0], child: crank, active: true, initial: 0.6}
  - {name: beta, type: revolute, parent: crank, at: [0.1, 0], child: coupler, initial: 0.6}
  - {name: psi, type: revolute, parent: ground, at: [0.3, 0], child: rocker, initial: 1.7}
loops:
  - {name: C, a: {body: coupler, at: [0.35, 0]}, b: {body: rocker, at: [0.3, 0]}}
inputs: [tau]
sensors:
  - {name: rocker_angle, kind: joint_position, joint: psi}
  - {name: coupler_angle, kind: joint_position, joint: beta}
  - {name: cx, kind: point_x, body: coupler, at: [0.35, 0]}
  - {name: cy, kind: point_y, body: coupler, at: [0.35, 0]}
  - {name: cvy, kind: point_vy, body: coupler, at: [0.175, 0]}
  - {name: cay, kind: point_ay, body: coupler, at: [0.175, 0]}
