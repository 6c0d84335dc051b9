# Seed 002's flexible-joint Sawyer (Rethink Robotics): the real arm's URDF (masses, centres of
# mass, inertia tensors, joint frames: examples/models/urdf/, Apache 2.0, PROVENANCE.md), reduced
# to three actuated joints by locking four, each actuated joint a series elastic actuator (Spong).
#
# Which joints: seed 002 does not say. j0 (base yaw), j1 (shoulder pitch) and j3 (elbow pitch)
# move the wrist in all three directions and carry the arm's inertia and gravity load; the wrist
# joints j4–j6 and the upper-arm roll j2 are locked. The pose (j1 = −0.6, j3 = 1.4, j5 = 0.6)
# keeps the hand in front of the base, far from the shoulder and elbow singularities.
#
# Spring constants: not in the URDF, not in seed 002, not published for Sawyer. Assumed: the
# values reported for the SEAs of Rethink's Baxter (843 N m/rad, shoulder and elbow), with a
# light damper (2 N m s/rad). Rotor inertias reflected to the link side (gear_ratio 1: the motor
# angle is on the link's scale, as seed 002's q_M): 0.3, 0.3, 0.1 kg m^2 (assumed, harmonic
# drive + rotor of that size). With these the first joint mode of the held arm is near 4–6 Hz,
# the range where seed 002's rigid inputs left visible vibration. Change them here: every
# method reads them.
name: sawyer_3dof_elastic
type: spatial_arm
urdf: urdf/sawyer.urdf
base: base
end_effector: right_hand
gravity: 9.81
joints:
  right_j0: {type: elastic, stiffness: 843, damping: 2, motor_inertia: 0.3, initial: 0.0}
  right_j1: {type: elastic, stiffness: 843, damping: 2, motor_inertia: 0.3, initial: -0.6}
  right_j2: {locked: 0.0}
  right_j3: {type: elastic, stiffness: 843, damping: 2, motor_inertia: 0.1, initial: 1.4}
  right_j4: {locked: 0.0}
  right_j5: {locked: 0.6}
  right_j6: {locked: 0.0}
  head_pan: {locked: 0.0}
inputs: [tau_j0, tau_j1, tau_j3]
sensors:
  - {name: hand_x, kind: point_x, link: right_hand}
  - {name: hand_y, kind: point_y, link: right_hand}
  - {name: hand_z, kind: point_z, link: right_hand}
  - {name: q_L0, kind: joint_angle, joint: right_j0}
  - {name: q_L1, kind: joint_angle, joint: right_j1}
  - {name: q_L3, kind: joint_angle, joint: right_j3}
  - {name: q_M0, kind: motor_angle, joint: right_j0}
  - {name: q_M1, kind: motor_angle, joint: right_j1}
  - {name: q_M3, kind: motor_angle, joint: right_j3}
  - {name: spring_j1, kind: spring_torque, joint: right_j1}
