# Quanser SRV02 rotary servo (high-gear configuration) + Quanser rotary flexible link module.
# For the real recording ../shared/data/rotary_flexible_link/ (5 s closed-loop ±30 deg square
# wave, 500 Hz), converted by scripts/data/rotary_flexible_link.py to columns
# t, V, theta_hub [rad], w_tip [m] (w_tip = L * alpha).
#
# Where the numbers come from. The data repository gives none of them except the link mass
# (0.065 kg, "by Quanser Manual" in its scripts). Every other value marked [Quanser nominal] is
# the nominal value of the Quanser SRV02 / rotary-flexible-link user manuals, written down from
# memory (not read from the data repository, not checked against a manual copy here);
# [derived] values are computed from them as stated; [assumed] values are choices.
#
#   SRV02, high gear [Quanser nominal]:
#     R_m = 2.6 Ohm, L_m = 0.18 mH            armature resistance / inductance
#     k_t = 7.68e-3 N m/A, k_m = 7.68e-3 V s/rad   motor torque / back-emf constants
#     K_g = 70 (14 x 5), eta_g = 0.9, eta_m = 0.69   gear ratio, gearbox / motor efficiency
#     J_eq = 2.08e-3 kg m^2   equivalent inertia at the output shaft (motor + gears + hub, no load)
#     B_eq = 0.004 N m s/rad  equivalent viscous friction at the output shaft
#   Flexible link [Quanser nominal]: L = 0.419 m, m = 0.065 kg, stiffness K_s = 1.3 N m/rad
#     (tip rotation against a static tip force; the manual's J_l = m L^2/3 = 3.80e-3 kg m^2 is
#     what this beam model computes itself as rho L^3/3).
name: quanser-rotary-flexible-link
type: flexible_link
parameters:
  E: 2.0e11          # [assumed] any E works; only EI matters. EI = K_s L / 3 = 0.181567 N m^2 [derived]
  I: 9.0783e-13      # [derived] I = EI / E = (1.3 * 0.419 / 3) / 2e11 m^4 (cantilever: K_s = 3 EI / L)
  rho: 0.155131      # [derived] m / L = 0.065 / 0.419 kg/m
  L: 0.419           # [Quanser nominal] link length [m]
  J_hub: 2.08e-3     # [Quanser nominal] J_eq, SRV02 high gear, output side [kg m^2]
  m_tip: 0           # [assumed] no tip mass
  J_tip: 0           # [assumed]
  zeta: 0.02         # [assumed] ~2 % (typical for a thin steel link; not a manual value)
modes: 2
inputs: [V]
sensors:
  - {name: theta_hub, kind: hub_angle}        # SRV02 encoder (4096 counts/rev: 0.088 deg steps)
  - {name: w_tip, kind: tip_deflection}       # L * alpha, alpha from the link's deflection sensor
effects:
  # Armature circuit; torque and back-emf referred to the output shaft through the gearbox:
  #   k_t = eta_g * eta_m * K_g * k_t_motor = 0.9 * 0.69 * 70 * 7.68e-3 = 0.3338496 N m/A [derived]
  #   k_e = K_g * k_m = 70 * 7.68e-3 = 0.5376 V s/rad [derived]
  - {type: motor_electrical, input: V, R: 2.6, L: 0.18e-3, k_t: 0.3338496, k_e: 0.5376}
  # B_eq at the output shaft [Quanser nominal]
  - {type: viscous_friction, input: V, b: 0.004}
notes: >
  Parameters are nominal (Quanser manuals, from memory) and derived values, not identified from
  this recording. The recording is closed-loop (controller undocumented); the model is driven by the
  recorded motor voltage and the measured hub angle (flexinv validate / diagnose).
