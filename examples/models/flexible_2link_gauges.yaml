# The planar 2-link arm of flexible_2link.yaml with a strain gauge at the base of each link and the
# joint encoders as sensors, as a lab would instrument it for `flexinv validate`/`diagnose`
# (docs/real_data.md). The second link's modulus is the data sheet's 91 GPa; the rig's strip is
# aluminium (70 GPa): the walk-through finds it.
name: flexible-2link-gauges
type: serial_arm
gravity: 0
links:
  - {length: 0.5, flexible: {E: 70e9, I: 1.333e-11, rho: 0.108, modes: 2, zeta: 0.01, h: 0.002}}
  - {length: 0.5, flexible: {E: 91e9, I: 1.333e-11, rho: 0.108, modes: 2, zeta: 0.01, h: 0.002}}  # link 2
joints:
  - {type: rigid, motor_inertia: 5e-6, gear_ratio: 50}
  - {type: rigid, motor_inertia: 5e-6, gear_ratio: 50, mass: 0.3}
payload: {mass: 0.1}
inputs: [tau1, tau2]
sensors:
  - {name: q1, kind: joint_angle, joint: 1}
  - {name: q2, kind: joint_angle, joint: 2}
  - {name: eps1, kind: strain, link: 1, x: 0.01}
  - {name: eps2, kind: strain, link: 2, x: 0.01}
