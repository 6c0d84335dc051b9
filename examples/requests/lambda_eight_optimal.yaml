# Seed 000 Fig. 10's figure-eight on the lambda robot (model-1) at its full size and speed:
# a = 0.12 m around (0.5, 0.866), peak end-effector speed 1.02 m/s, inverted by least elastic
# energy with the end-effector on the curve over the path window (bvp stops at 0.58 of this size,
# where the end-effector's decoupling matrix changes sign: docs/requests.md, *Which motions are
# invertible*). The path is given its duration, 1.245 s (0.2 s ramps; the peak speed 1.0204 m/s
# follows), a multiple of the 200 Hz collocation's step. Exact Hessians: 4 Ipopt iterations,
# about 6 s; the replay tracks the curve to 2e-7 m.
model: ../models/lambda_model1.yaml
method: optimal
output: [ee_x, ee_y]
path: {type: figure_eight, center: [0.5, 0.8660], a: 0.12, duration: 1.245, accel_time: 0.2}
pre_actuation: 0.3
post_actuation: 0.3
sample_rate: 1000
optimal: {exact_hessian: true, collocation_rate: 200}
