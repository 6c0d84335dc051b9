# Inversion by optimisation (optimal) of the TEMSRAD tip as temsrad_tip_optimal.yaml, for hardware:
# a small weight on the input rate. The least elastic energy alone has near-impulses (a 2.6 N m
# pulse one sample before the window, docs/requests.md); with this weight the input is smooth
# (peak 0.115 N m), the replay follows the path to 1e-10 and Ipopt needs one iteration.
model: ../models/temsrad_arm.yaml
method: optimal
output: theta_tip
path: {type: rest_to_rest, start: [0.0], end: [0.5], duration: 1.0, order: 9}
pre_actuation: 0.5
post_actuation: 0.5
sample_rate: 1000
optimal: {rate_weight: 1e-7}
