# Seed 000's flexible parallel "lambda" robot, model-2: the model-1 (lambda_model1.yaml) that
# the paper improved after comparing it with the real robot — the long link's height (thickness,
# -2.3 %) and bending stiffness EI (-2.8 %) lowered to Table 1's model-2 frequencies (2.46, 20.30,
# 37.23, 70.81, 110.4, 145.5 Hz; reproduced within 1.6 %), and the short link flexible (2 modes,
# first 14 Hz on its joints, as the paper found). The "real robot" of `flexinv compare --plant`.
# Model-1's description:
#
# two linear drives on one rail; the long link (flexible, 6 planar modes) on a passive revolute
# joint on carriage 2; the short link (rigid) on a passive revolute joint on carriage 1, its end
# joined to the long link by a third passive revolute joint (the kinematic loop); an end-effector
# body at the long link's free end. Horizontal plane: no gravity. Inputs: the drive forces [N].
#
# The paper gives no geometry. The long link's section and the bodies fixed to it reproduce its
# Table 1 (2.49, 20.42, 37.48, 71.18, 110.7, 145.8 Hz) within 1.6 % — fitted by
# scripts/fit_lambda_geometry.py on the long link alone, pinned at carriage 2 and held
# transversely at the loop joint, as in the paper's ANSYS analysis; see docs/models.md
# (*The lambda robot*). `flexinv modes lambda_model1.yaml --hold s1,s2` prints both.
#
#        end-effector
#            o
#           /          long link: 1.0 m spring-steel strip 50 x 2.20 mm, joint at 0.43 m
#          /
#   loop  o  joint body (1.29 kg)
#        / \          short link: 0.43 m, flexible (first mode 14 Hz)
#       /   \
#  ====o=====o======= rail (x); carriage 2 at s2, carriage 1 at s1
#     s2     s1
name: lambda_model2
type: planar_multibody
gravity: 0
bodies:
  - {name: carriage1, mass: 2.0, inertia: 0.01}
  - {name: carriage2, mass: 2.0, inertia: 0.01}
  - name: short
    beam: {length: 0.43, E: 70e9, I: 3.1577e-11, rho: 0.814, h: 0.003, modes: 2, zeta: 0.01}
  - name: long
    beam: {length: 1.0, E: 218.78e9, I: 4.4543e-11, rho: 0.864646, h: 0.0022029, modes: 6,
           zeta: 0.01, elements: 40}
  - {name: joint_body, mass: 1.2887, inertia: 3.7159e-4}
  - {name: end_effector, mass: 0.23868, inertia: 1.8504e-4}
joints:
  - {name: s1, type: prismatic, parent: ground, at: [0, 0], child: carriage1, active: true,
     damping: 5, initial: 0.43}
  - {name: s2, type: prismatic, parent: ground, at: [0, 0], child: carriage2, active: true,
     damping: 5, initial: 0.0}
  - {name: alpha1, type: revolute, parent: carriage1, at: [0, 0], child: short, initial: 2.0944}
  - {name: alpha2, type: revolute, parent: carriage2, at: [0, 0], child: long, initial: 1.0472}
  - {name: joint_fix, type: fixed, parent: long, at: 0.42992, child: joint_body}
  - {name: ee_fix, type: fixed, parent: long, at: 1.0, child: end_effector}
loops:
  - {name: middle_joint, a: {body: short, at: 0.43}, b: {body: long, at: 0.42992}}
inputs: [F1, F2]
sensors:
  - {name: ee_x, kind: point_x, body: end_effector}
  - {name: ee_y, kind: point_y, body: end_effector}
  # seed 001's λ-output: the end-effector of the mechanism with its deflections scaled by 0.7
  - {name: ee_x_07, kind: point_x, body: end_effector, deflection_scale: 0.7}
  - {name: ee_y_07, kind: point_y, body: end_effector, deflection_scale: 0.7}
  - {name: drive1, kind: joint_position, joint: s1}
  - {name: drive2, kind: joint_position, joint: s2}
  - {name: drive1_velocity, kind: joint_velocity, joint: s1}
  - {name: drive2_velocity, kind: joint_velocity, joint: s2}
  - {name: strain_below, kind: strain, body: long, at: 0.38}
  - {name: strain_above, kind: strain, body: long, at: 0.48}
  - {name: alpha1_angle, kind: joint_position, joint: alpha1}
  - {name: alpha2_angle, kind: joint_position, joint: alpha2}
