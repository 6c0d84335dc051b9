# Stable inversion of the flexible 2-link arm (nonlinear, non-minimum phase at the tip): the tip
# moves 28 mm in 1 s, rest to rest. The input starts before the motion (pre-actuation) and the
# links ring out after it; both lengths are chosen from the zero dynamics. (Larger motions of this
# arm do not converge: at a few millimetres of deflection the tip's decoupling matrix loses rank,
# see docs/requests.md.)
model: ../models/flexible_2link.yaml
method: bvp
output: [x_tip, y_tip]
path:
  type: rest_to_rest
  start: [0.6, 0.25]
  end: [0.62, 0.27]
  duration: 1.0
  order: 9
sample_rate: 500
