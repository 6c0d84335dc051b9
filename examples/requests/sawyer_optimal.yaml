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
# rest to rest, with exact Hessians: 2 Ipopt iterations from bvp's inverse (the hand is minimum
# phase: dae's), about 2.8 s on this machine (the 2 s target of issue #20 is not met), elastic energy
# 0.56642. That point is stationary to tol 1e-5 but not the least energy: the problem is nonconvex
# there (Ipopt regularises the Hessian by about 1e-3 at every step) and slopes gently; with
# tol: 1e-7 Ipopt crawls, then leaves with one long step and ends at 0.56102 (1 % less) after 28
# iterations, 31 s, with other inputs: up to 2 N m apart on the path window and 15 N m outside
# it (another pre- and post-actuation). tol 1e-5 stays the shipped one: the cheap stationary
# point, stated as such. The replay tracks the hand to 2e-8 m. Collocated at 100 Hz
# (collocation_rate: 100, the output still at 500 Hz) Ipopt reaches the least energy, 0.56102, in
# 4 iterations and 0.6 s, the replay within 1.3e-5 m (bench/sawyer_bench.sh).
optimal: {exact_hessian: true, tol: 1e-5}
