# Seed 000 Fig. 10: the lambda robot's end-effector on a figure-eight, peak speed 1.02 m/s,
# by stable inversion.
model: ../models/lambda_model1.yaml
method: bvp
output: [ee_x, ee_y]
path: {type: figure_eight, center: [0.5, 0.8660], a: 0.12, max_speed: 1.02, accel_time: 0.2}
sample_rate: 1000
