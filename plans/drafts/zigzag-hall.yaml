# A hall with a row of columns: sleeves set at three stations along the south wall.
# The operator weaved between S1 and S2 around a column that is not in the way and
# clipped the next one; between S2 and S3 the route is fine. `trackpilot plan optimise
# --fewer-turns` drives S1 to S2 in one line (docs/planning.md).
plan: 1
name: Hall C, sleeves along the south wall (first draft)
site:
  boundary: [[0, 0], [26, 0], [26, 12], [0, 12]]
  obstacles:
    - {name: column K1, polygon: [[7.8, 5.8], [8.2, 5.8], [8.2, 6.2], [7.8, 6.2]]}
    - {name: column K2, polygon: [[13.8, 5.8], [14.2, 5.8], [14.2, 6.2], [13.8, 6.2]]}
    - {name: column K3, polygon: [[19.8, 5.8], [20.2, 5.8], [20.2, 6.2], [19.8, 6.2]]}
tolerance: 0.05
start: {x: 2.0, y: 3.0, heading: 0}
route:
  - line: 2.0
  - station: {id: S1, at: [4.0, 3.0], work: set-sleeves, duration: 150}
  - turn: left                      # around column K1, which is not in the way
  - line: 0.5
  - turn: right
  - line: 2.0
  - turn: right
  - line: 0.5
  - turn: left
  - line: 2.4
  - station: {id: S2, at: [15.0, 3.0], work: set-sleeves, duration: 150}
  - line: 6.0
  - station: {id: S3, at: [21.0, 3.0], work: set-sleeves, duration: 150}
