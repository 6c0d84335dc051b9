# TEMSRAD single flexible link, seed 004 (Table 2). Air-pad supported, horizontal: no gravity.
# Note: with these parameters a pinned-hub Euler–Bernoulli model gives about 4.9/24.7/77 Hz, not
# the 7.26/18.21/42.41 Hz the paper states; treat the numbers as a plausible arm.
name: temsrad-arm
type: flexible_link
parameters:
  E: 6.4081e9        # Young modulus [Pa] (identified by a beam test)
  I: 2.95e-11        # second moment of area [m^4]
  rho: 0.09          # mass per length [kg/m]
  L: 0.387           # length [m]
  J_hub: 0.0016      # hub inertia J_o [kg m^2]
  m_tip: 0.155       # payload mass m_p [kg]
  J_tip: 1.73e-9     # payload rotary inertia J_p [kg m^2]
  zeta: 0.034        # modal damping ratio (log decrement, joint clamped)
  h: 0.0015          # beam thickness for surface strain [m] (assumed; not in the paper)
modes: 3
inputs: [tau]
sensors:
  - {name: theta_hub, kind: hub_angle}
  - {name: dtheta_hub, kind: hub_velocity}
  - {name: w_tip, kind: tip_deflection}
  - {name: theta_tip, kind: tip_angle}
  - {name: eps_base, kind: strain, x: 0.02}
  - {name: eps_mid, kind: strain, x: 0.19}
  - {name: a_tip, kind: tip_acceleration}
effects: []
# Seed 004 also identifies Karnopp friction (tau_c = 0.0055 N m, tau_s = 0.065 N m) and a torque
# saturation of ±0.214 N m; those become `effects:` entries once effects are available.
