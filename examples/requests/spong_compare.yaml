# Seed 001's flexible-joint 2-link arm in a horizontal plane: the tip moves 0.7 m in 0.6 s, rest to
# rest. `flexinv compare` on this request is seed 002's Fig. 2 (rigid vs flexible-joint inputs).
model: ../models/spong_2link_horizontal.yaml
method: dae
output: [x_tip, y_tip]
path:
  type: rest_to_rest
  start: [1.5, 0.2]
  end: [1.0, 0.8]
  duration: 0.6
  order: 9
pre_actuation: 0.0
post_actuation: 0.5
sample_rate: 1000
