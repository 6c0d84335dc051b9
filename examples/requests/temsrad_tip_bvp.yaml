# Stable inversion (bvp) of the TEMSRAD link's non-minimum-phase tip angle: 0.5 rad in 1 s; the hub
# torque starts before the motion (pre-actuation) and rings out after it.
model: ../models/temsrad_arm.yaml
method: bvp
output: theta_tip
path: {type: rest_to_rest, start: [0.0], end: [0.5], duration: 1.0, order: 9}
pre_actuation: 0.5
post_actuation: 0.5
sample_rate: 1000
