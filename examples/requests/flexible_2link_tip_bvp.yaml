# Stable inversion of the flexible 2-link arm (nonlinear, non-minimum phase at the tip): the tip
# moves 14 mm in 1 s, rest to rest. The input starts before the motion (pre-actuation) and the
# links ring out after it; both lengths are chosen from the zero dynamics. (Larger motions of this
# arm do not converge: with the links' clamped-free mode shapes the continuation in the size of
# the motion stops at 0.88 of a 28 mm one; see docs/requests.md.)
model: ../models/flexible_2link.yaml
method: bvp
output: [x_tip, y_tip]
path:
  type: rest_to_rest
  start: [0.6, 0.25]
  end: [0.61, 0.26]
  duration: 1.0
  order: 9
sample_rate: 500
