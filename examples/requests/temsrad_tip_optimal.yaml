# Inversion by optimisation (optimal) of the TEMSRAD link's non-minimum-phase tip angle: 0.5 rad in
# 1 s held on the path window [0, 1 s], least elastic energy over -0.5 .. 1.5 s, at rest at both
# ends; the output is free before and after the window (it moves ahead of the path, as bvp's does).
model: ../models/temsrad_arm.yaml
method: optimal
output: theta_tip
path: {type: rest_to_rest, start: [0.0], end: [0.5], duration: 1.0, order: 9}
pre_actuation: 0.5
post_actuation: 0.5
sample_rate: 1000
