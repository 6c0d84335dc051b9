# sawyer_3dof_elastic.yaml with the robot's joint position controllers: each input is the motor
# position command q_c of a PD around the motor, u = kp (q_c − q_M) − kd q̇_M (effect joint_pd,
# docs/models.md). Seed 002 sends q_M at 500 Hz to these controllers; their gains are not
# published: assumed kp = 400 N m/rad, kd = 20 N m s/rad (shoulder), 150 and 6 (elbow) — motor
# loops of about 6 Hz, critically damped or below on the rotor inertias. Every method inverts
# for the commands directly; `flexinv compare` plays them through this closed loop (seed 002
# Fig. 2b). The rest is the torque-driven file's, line for line.
name: sawyer_3dof_pd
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
inputs: [qc_j0, qc_j1, qc_j3]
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
effects:
  - {type: joint_pd, input: qc_j0, kp: 400, kd: 20}
  - {type: joint_pd, input: qc_j1, kp: 400, kd: 20}
  - {type: joint_pd, input: qc_j3, kp: 150, kd: 6}
