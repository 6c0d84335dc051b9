# Stable inversion of the lambda robot (seed 000, model-1) on a figure-eight: seed 000 Fig. 10's
# shape at a third of the size and speed used for the full one (a = 0.04 m, peak 0.34 m/s) —
# the figure-eight of a = 0.12 m at 1.02 m/s stops at 0.58 of its size, where the end-effector's
# decoupling matrix changes sign (docs/requests.md, *Which motions are invertible*).
model: ../models/lambda_model1.yaml
method: bvp
output: [ee_x, ee_y]
path: {type: figure_eight, center: [0.5, 0.8660], a: 0.04, max_speed: 0.34, accel_time: 0.2}
pre_actuation: 0.3
post_actuation: 0.3
sample_rate: 1000
bvp: {tol: 0.01}
