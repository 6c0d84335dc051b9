# Seed 000 Fig. 9's whole line on the lambda robot (model-1): (0.5, 0.866) → (0.8, 0.766) m, peak
# end-effector speed 1.24 m/s, inverted by least elastic energy with the end-effector on the line
# over the path window. bvp cannot invert this motion (the end-effector's decoupling matrix changes
# sign at about 1 cm of deflection, the line deflects the long link by 4 cm: docs/requests.md,
# *Which motions are invertible*); optimal does not need the relative degree to hold.
# The path is given its duration, 0.405 s (0.15 s ramps; the cruise speed 1.2401 m/s follows), a
# multiple of the 200 Hz collocation's step: its nodes carry the window's ends. Exact Hessians:
# 6 Ipopt iterations, about 5 s; the output at 1 kHz from the collocation's interpolation (the
# replay tracks the line to 2e-6 m; 1 kHz collocation: the same inverse to 2e-4 of its energy in
# 15 iterations, 130 s).
model: ../models/lambda_model1.yaml
method: optimal
output: [ee_x, ee_y]
path: {type: line, start: [0.5, 0.8660], end: [0.8, 0.7660], duration: 0.405, accel_time: 0.15}
pre_actuation: 0.3
post_actuation: 0.3
sample_rate: 1000
optimal: {exact_hessian: true, collocation_rate: 200}
