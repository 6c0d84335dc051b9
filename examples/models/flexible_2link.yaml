# Planar 2-link arm with flexible aluminium links and rigid joints, horizontal plane.
# Illustrative parameters (not from a seed): 0.5 m links, 20 mm x 2 mm strip (I = 1.333e-11 m^4),
# aluminium (E = 70 GPa, rho = 2700 kg/m^3 * 4e-5 m^2 = 0.108 kg/m); 0.3 kg elbow motor,
# 0.1 kg payload; geared motors (N = 50) with 5e-6 kg m^2 rotors.
name: flexible-2link
type: serial_arm
gravity: 0
links:
  - {length: 0.5, flexible: {E: 70e9, I: 1.333e-11, rho: 0.108, modes: 2, zeta: 0.01, h: 0.002}}
  - {length: 0.5, flexible: {E: 70e9, I: 1.333e-11, rho: 0.108, modes: 2, zeta: 0.01, h: 0.002}}
joints:
  - {type: rigid, motor_inertia: 5e-6, gear_ratio: 50}
  - {type: rigid, motor_inertia: 5e-6, gear_ratio: 50, mass: 0.3}
payload: {mass: 0.1}
inputs: [tau1, tau2]
sensors:
  - {name: x_tip, kind: tip_x}
  - {name: y_tip, kind: tip_y}
  - {name: w1, kind: link_deflection, link: 1}
  - {name: w2, kind: link_deflection, link: 2}
  - {name: eps1, kind: strain, link: 1, x: 0.01}
initial: {theta1: -0.6, theta2: 1.4}
