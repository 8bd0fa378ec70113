# A service corridor in the basement: sleeves for the sprinkler main through the
# corridor's side wall every 6 m. The corridor is a dead end and too narrow to turn in
# (3 m wide), so the vehicle drives in with its robot working on the way and reverses out.
plan: 1
name: Basement corridor B, sprinkler sleeves
site:
  boundary: [[0, 0], [42, 0], [42, 3], [0, 3]]
  obstacles:
    - {name: cable drum, polygon: [[17.0, 2.55], [18.2, 2.55], [18.2, 3.0], [17.0, 3.0]]}
    - {name: fire door recess, polygon: [[29.0, 0.0], [30.4, 0.0], [30.4, 0.3], [29.0, 0.3]]}
  # What the robot can measure to correct the estimate (landmark checks): the side
  # walls' faces and target plates on the north wall every 6 m.
  landmarks:
    - {id: wall-S, face: [[0, 0], [42, 0]]}
    - {id: wall-N, face: [[0, 3], [42, 3]]}
    - {id: T6, mark: [6.0, 3.0]}
    - {id: T12, mark: [12.0, 3.0]}
    - {id: T24, mark: [24.0, 3.0]}
    - {id: T30, mark: [30.0, 3.0]}
    - {id: T36, mark: [36.0, 3.0]}
tolerance: 0.05
start: {x: 2.5, y: 1.5, heading: 0}
route:
  - line: 0.05                     # take up the slack before the first measured move
  - line: 5.95
  - station: {id: K1, at: [8.5, 1.5], work: core-sleeve-150, duration: 300}
  - line: 6.0
  - station: {id: K2, at: [14.5, 1.5], work: core-sleeve-150, duration: 300}
  - line: 6.0
  - station: {id: K3, at: [20.5, 1.5], work: core-sleeve-150, duration: 300}
  - line: 6.0
  - station: {id: K4, at: [26.5, 1.5], work: core-sleeve-150, duration: 300}
  - line: 6.0
  - station: {id: K5, at: [32.5, 1.5], work: core-sleeve-150, duration: 300}
  # Back out: a reversal, so the slack is now on the other side of the tracks.
  - line: -3.0
  - station: {id: K6, at: [29.5, 1.5], work: core-sleeve-100, duration: 240}
  - line: -27.0
