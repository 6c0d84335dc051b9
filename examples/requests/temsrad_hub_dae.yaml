# Servo-constraint (DAE) inversion of the TEMSRAD link with the hub angle as output: minimum
# phase (the zero dynamics are the clamped beam's damped modes), so dae integrates them forward.
model: ../models/temsrad_arm.yaml
method: dae
output: theta_hub
path: {type: rest_to_rest, start: [0.0], end: [0.5], duration: 1.0, order: 9}
pre_actuation: 0.0
post_actuation: 0.5
sample_rate: 1000
