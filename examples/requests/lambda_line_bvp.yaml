# Seed 000 Fig. 9: the lambda robot's end-effector along a line, peak speed 1.24 m/s (0.3 m
# across the workspace), stable inversion (non-minimum phase at the end-effector): the drives start before the motion.
model: ../models/lambda_model1.yaml
method: bvp
output: [ee_x, ee_y]
path: {type: line, start: [0.5, 0.8660], end: [0.8, 0.7660], max_speed: 1.24, accel_time: 0.15}
sample_rate: 1000
pre_actuation: 0.3
post_actuation: 0.3
