# OSU single flexible link, seed 003 (Table 1): 6061-T6 aluminium, 1 m long, 1/16 in thick,
# direct-drive DC motor, counterbalanced by a rigid appendage of equal mass.
#
# Numbers taken from the paper: E = 68.944 GPa, I = 3.350e-11 m^4, L = 1.0 m, thickness 1/16 in.
# Numbers derived or assumed (documented in docs/models.md):
#   width b = 12 I / h^3 = 0.1005 m (≈ 4 in), area A = b h = 1.595e-4 m^2,
#   rho = 2700 kg/m^3 · A = 0.4307 kg/m (6061-T6 density 2700 kg/m^3), beam mass 0.4307 kg;
#   counterbalance: equal mass 0.4307 kg as a point mass at 0.381 m: 0.4307 · 0.381^2 = 0.06252;
#   motor rotor + hub: 0.0020 kg m^2 (assumed; not given) -> J_hub = 0.0645 kg m^2;
#   tip lamp (camera target): 0.010 kg (assumed); zeta = 0.008 (Table 3, lowest measured ratio).
name: osu-arm
type: flexible_link
parameters:
  E: 68.944e9
  I: 3.350e-11
  rho: 0.4307
  L: 1.0
  J_hub: 0.0645
  m_tip: 0.010
  J_tip: 0.0
  zeta: 0.008
  h: 0.0015875
modes: 4
inputs: [tau]
sensors:
  - {name: theta_hub, kind: hub_angle}
  - {name: dtheta_hub, kind: hub_velocity}
  - {name: w_tip, kind: tip_deflection}
  - {name: theta_tip, kind: tip_angle}
  - {name: eps_base, kind: strain, x: 0.05}
  - {name: a_tip, kind: tip_acceleration}
effects: []
