# The whole Sawyer arm (Rethink Robotics URDF, examples/models/urdf/) with every joint a series
# elastic actuator: 7 link angles and 7 motor angles (14 coordinates). Spring constants assumed
# as in sawyer_3dof_elastic.yaml: 843 N m/rad for j0–j3 (Baxter's shoulder and elbow SEAs) and
# 250 N m/rad for the wrist j4–j6 (Baxter's wrist SEAs); rotor inertias reflected to the link
# side (gear ratio 1). The head is locked at 0. Used by the benchmarks (bench/bench_models.cpp).
name: sawyer_7dof_elastic
type: spatial_arm
urdf: urdf/sawyer.urdf
base: base
end_effector: right_hand
gravity: 9.81
joints:
  right_j0: {type: elastic, stiffness: 843, damping: 2, motor_inertia: 0.3, initial: 0.0}
  right_j1: {type: elastic, stiffness: 843, damping: 2, motor_inertia: 0.3, initial: -0.6}
  right_j2: {type: elastic, stiffness: 843, damping: 2, motor_inertia: 0.1, initial: 0.0}
  right_j3: {type: elastic, stiffness: 843, damping: 2, motor_inertia: 0.1, initial: 1.4}
  right_j4: {type: elastic, stiffness: 250, damping: 0.5, motor_inertia: 0.02, initial: 0.0}
  right_j5: {type: elastic, stiffness: 250, damping: 0.5, motor_inertia: 0.02, initial: 0.6}
  right_j6: {type: elastic, stiffness: 250, damping: 0.5, motor_inertia: 0.01, initial: 0.0}
sensors:
  - {name: hand_x, kind: point_x, link: right_hand}
  - {name: hand_y, kind: point_y, link: right_hand}
  - {name: hand_z, kind: point_z, link: right_hand}
