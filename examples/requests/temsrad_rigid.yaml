# Rigid-body inversion of the TEMSRAD link: the tip angle moves 0.5 rad in 1 s.
model: ../models/temsrad_arm.yaml
method: rigid
output: theta_tip
path: {type: rest_to_rest, start: [0.0], end: [0.5], duration: 1.0, order: 9}
pre_actuation: 0.5
post_actuation: 0.5
sample_rate: 1000
