# Precompute rigid-baseline trajectories of the TEMSRAD link for three tip angles and two
# durations (6 jobs): flexinv batch examples/batch/temsrad_grid.yaml --store lab.db
request: ../requests/temsrad_rigid.yaml
grid:
  path.end: [[0.25], [0.5], [1.0]]
  path.duration: [0.8, 1.2]
