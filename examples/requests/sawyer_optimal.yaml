# Seed 002's case: the flexible-joint Sawyer (three elastic joints) moves its hand along an
# oscillating spatial path — a 7th-order rest-to-rest polynomial with a sine of it on top (seed
# 002 §4) — in 2.5 s, inputs at 500 Hz (the rate the robot's joint controllers take).
model: ../models/sawyer_3dof_elastic.yaml
method: optimal
output: [hand_x, hand_y, hand_z]
path: {type: oscillation, start: [0.7127, 0.1603, 0.1234], end: [0.65, 0.0, 0.25],
       amplitude: [0.0, 0.08, 0.05], cycles: 2, duration: 2.5, order: 9}
pre_actuation: 0.25
post_actuation: 0.5
sample_rate: 500
# The least elastic energy with the hand on the path over [0, 2.5 s] (seed 002's objective), from
# rest to rest, with exact Hessians, started from bvp's inverse (the hand is minimum phase: dae's).
# The problem is nonconvex there (Ipopt regularises the Hessian by about 1e-3 at every step) and
# has a stationary point at elastic energy 0.56642, 1 % above the least, 0.56102: which of the two
# tol 1e-5 stops at depends on the start's last digits. From today's start Ipopt reaches the least
# energy, 0.56102, in 9 iterations, about 8 s on this machine (the 2 s target of issue #20 is not
# met on this 500 Hz grid); until dae's iteration matrix became a difference quotient (2026-12-24,
# the start moved by about 1e-10) it stopped at 0.56642 after 2 iterations, 2.8 s, and needed
# tol: 1e-7 and 31 s to reach 0.56102. The replay tracks the hand to 2e-8 m. Collocated at 100 Hz
# (collocation_rate: 100, the output still at 500 Hz) Ipopt reaches the least energy, 0.56102, in
# 4 iterations and 0.7 s, the replay within 1.3e-5 m (bench/sawyer_bench.sh).
optimal: {exact_hessian: true, tol: 1e-5}
