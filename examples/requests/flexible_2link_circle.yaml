# Rigid-body inversion of the flexible 2-link arm drawing a circle of 0.1 m radius at 0.2 m/s.
model: ../models/flexible_2link.yaml
method: rigid
output: [x_tip, y_tip]
path: {type: circle, center: [0.6, 0.35], radius: 0.1, start_angle: 0, turns: 1, max_speed: 0.2}
post_actuation: 0.5
sample_rate: 500
