# Seed 002's case through the joint position controllers (sawyer_3dof_pd.yaml): the inputs are
# motor-position commands. The flexible-joint Sawyer (three elastic joints) moves its hand along an
# oscillating spatial path — a 7th-order rest-to-rest polynomial with a sine of it on top (seed
# 002 §4) — in 2.5 s, inputs at 500 Hz (the rate the robot's joint controllers take).
model: ../models/sawyer_3dof_pd.yaml
method: dae
output: [hand_x, hand_y, hand_z]
path: {type: oscillation, start: [0.7127, 0.1603, 0.1234], end: [0.65, 0.0, 0.25],
       amplitude: [0.0, 0.08, 0.05], cycles: 2, duration: 2.5, order: 9}
pre_actuation: 0.25
post_actuation: 0.5
sample_rate: 500
