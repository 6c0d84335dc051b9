# KUKA KR300 R2500 ultra (Quantec), 200 kg payload: axis 1 (vertical) as one elastic joint.
# For the recordings ../shared/data/kuka_kr300_weigand/csv/recorded_{A,B,C}.csv, converted by
# scripts/data/kuka_axis1.py to columns t, tau [N m], q_motor [rad], q_link [rad].
#
# Convention: everything on the AXIS (link) side, gear_ratio 1. The motor encoder is recorded
# already scaled to the axis side, so q_motor is the motor angle / G; the measured motor torque
# (act_torque_abs_nm_ax1, motor side) is multiplied by G = 1798/7 = 256.857 in the converter
# (lossless gearbox assumed), and the rotor inertia is referred to the axis side as J_m G^2.
# (Equivalent: gear_ratio 256.857, motor_inertia 0.00923, raw motor torque and q_motor = G * angle;
#  scripts/data/kuka_axis1.py --convention motor writes that data file.)
#
# Sources (../shared/data/kuka_kr300_weigand/PARAMETERS.md, from the repo's RTB model and `para`):
#   J_m = 0.00923 kg m^2 (motor side), G = 1798/7, c = 4.5778e6 N m/rad (para.c_rad_ff, link side).
# Horizontal plane (axis 1 is vertical): gravity 0; the arm's own gravity loads act on axes 2, 3.
name: kuka-kr300-axis1
type: serial_arm
gravity: 0
links:
  # Only the inertia about axis 1 matters here (no gravity, one joint): com 0 puts it all in
  # `inertia`. 1077.8 kg m^2 = links 1..6 + payload about axis 1 at the mean configuration of
  # recording A (axes 2..6 at -79.7, 75.2, -15.2, 3.4, -17.9 deg; start pose [0, -90, 90, 0, 0, 0]
  # deg + recorded motion), computed by scripts/data/kuka_axis1_inertia.py from the standard-DH
  # parameters, masses, COMs and inertias of PARAMETERS.md (links 2..6 + payload alone: 1048.0;
  # link 1, the carousel that axis 1 turns: 29.8). Over recording A the configuration-dependent
  # value ranges 755..1583 kg m^2 (B: mean config 746.7, range 134..948; C: 816.1, 519..1107).
  - length: 1.0        # [assumed] irrelevant without gravity and tip sensors
    mass: 1124.77      # links 1..6 + axis-6 mass + payload (395.40+339.12+105.21+35.80+31.46+217.78)
    com: 0
    inertia: 1077.8    # [derived] link-side inertia about axis 1, recording A (see above)
joints:
  - type: elastic
    stiffness: 4.5778e6  # gearbox stiffness, link side [N m/rad] (para.c_rad_ff(1))
    # [assumed] 5 % of critical for the free-free joint mode: omega = sqrt(c (1/J_l + 1/J_m')) =
    # 108.5 rad/s (17.3 Hz), mu = J_l J_m'/(J_l + J_m') = 389 kg m^2, d = 2 * 0.05 * omega * mu.
    damping: 4.22e3
    motor_inertia: 608.96  # J_m G^2 = 0.00923 * (1798/7)^2 [kg m^2], axis side
    # Friction is left out on purpose (for the diagnosis to find). Nominal values, link side:
    # RTB B = 0.001476346 (motor side) -> 97.4 N m s/rad; RTB Tc = 0.732 N m (motor) -> 188 N m;
    # the repo's identified f_vis = 2050 N m s/rad, f_coul = 285 N m (own friction law).
    motor_viscous: 0
    gear_ratio: 1
inputs: [tau]
sensors:
  - {name: q_motor, kind: motor_angle, joint: 1}   # motor encoder, axis side
  - {name: q_link, kind: joint_angle, joint: 1}    # secondary (link-side) encoder
effects: []
notes: >
  One-axis model: the configuration-dependent inertia (axes 2..3 move by tens of degrees), the
  Coriolis/centrifugal torques and the inertial coupling from the accelerations of axes 2..6 are
  not modelled; J_l is a constant at recording A's mean configuration.
