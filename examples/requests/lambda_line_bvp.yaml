# Stable inversion of the lambda robot (seed 000, model-1): the end-effector is non-minimum
# phase (3 unstable zeros), so the drives start 0.3 s before the motion. The line of seed 000
# Fig. 9 at 0.3 of its size (0.095 m, peak 0.37 m/s, same timing): the largest part of it this
# 6-mode model's end-effector can be inverted for — beyond about 1 cm of deflection the
# decoupling matrix of the end-effector output changes sign (docs/requests.md, *Which motions
# are invertible*). bvp.tol 0.01: the replay still tracks the path to 5e-6 m with 180 nodes
# instead of 2500.
model: ../models/lambda_model1.yaml
method: bvp
output: [ee_x, ee_y]
path: {type: line, start: [0.5, 0.8660], end: [0.59, 0.8360], duration: 0.405, accel_time: 0.15}
pre_actuation: 0.3
post_actuation: 0.3
sample_rate: 1000
bvp: {tol: 0.01}
