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
# rest to rest; collocated every 10 ms with exact Hessians: 12 Ipopt iterations, about 11 s on
# this machine (the default 2 ms grid with limited-memory Hessians does not converge; the 2 s
# target of issue #20 is not met yet). The inputs are interpolated to the 500 Hz grid.
optimal: {collocation_rate: 100, exact_hessian: true}
