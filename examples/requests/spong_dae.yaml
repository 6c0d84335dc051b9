# Servo-constraint (DAE) inversion of seed 001's flexible-joint 2-link arm (vertical plane):
# the tip moves 0.7 m in 2 s, rest to rest.
model: ../models/spong_2link.yaml
method: dae
output: [x_tip, y_tip]
path:
  type: rest_to_rest
  start: [1.5, 0.2]
  end: [1.0, 0.8]
  duration: 2.0
  order: 9
pre_actuation: 0.0
post_actuation: 0.5
sample_rate: 1000
