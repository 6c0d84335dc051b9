# The same arm as spong_2link.yaml moving in a horizontal plane (no gravity): at rest after the
# motion the open-loop arm is neutrally stable, so what remains of the motion is the vibration of
# the joint springs — the residual vibration `flexinv compare` reports. (In the vertical plane an
# upper pose held by a constant torque is an unstable equilibrium, and compare shows the drift.)
# Planar 2-link flexible-joint arm (Spong model), seed 001 Tables 1-2.
# From the paper: links 1.000 m / 1.000 kg; motor inertia 2.0e-4 kg m^2, viscous damping
# 1.0e-3 N m s/rad, joint stiffness 500 N m/rad (both joints); armature 1.6 ohm and torque
# constant 0.26 N m/A (used by the motor-electrics effect once effects are available).
# Assumed (not in the paper): uniform slender links (centre of mass at L/2, inertia m L^2/12),
# gear ratio 1 (as in the paper's equations with r = 1), no spring damping, no payload, the arm
# moving in a vertical plane with g = 9.81 m/s^2 (the paper's model has a gravity term g(q)).
name: spong-2link-horizontal
type: serial_arm
gravity: 0.0
links:
  - {length: 1.0, mass: 1.0}
  - {length: 1.0, mass: 1.0}
joints:
  - {type: elastic, stiffness: 500, motor_inertia: 2.0e-4, motor_viscous: 1.0e-3}
  - {type: elastic, stiffness: 500, motor_inertia: 2.0e-4, motor_viscous: 1.0e-3}
inputs: [tau1, tau2]
sensors:
  - {name: x_tip, kind: tip_x}
  - {name: y_tip, kind: tip_y}
  - {name: q1, kind: joint_angle, joint: 1}
  - {name: q2, kind: joint_angle, joint: 2}
  - {name: motor1, kind: motor_angle, joint: 1}
  - {name: motor2, kind: motor_angle, joint: 2}
  - {name: tau_s1, kind: spring_torque, joint: 1}
  - {name: tau_s2, kind: spring_torque, joint: 2}
initial: {theta1: -0.5, theta2: 1.2}   # elbow-up pose; sets the inverse-kinematics branch
