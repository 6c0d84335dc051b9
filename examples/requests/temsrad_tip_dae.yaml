# The tip angle of the TEMSRAD link is non-minimum phase: dae refuses it and names bvp.
model: ../models/temsrad_arm.yaml
method: dae
output: theta_tip
path: {type: rest_to_rest, start: [0.0], end: [0.5], duration: 1.0, order: 9}
pre_actuation: 0.5
post_actuation: 0.5
sample_rate: 1000
