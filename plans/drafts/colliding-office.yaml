# The office floor of plans/office-floor.yaml as a hurried operator first wrote it: the
# way up into the north corridor turns too early, between columns A3 and B3, and
# backs up to N1. It collides
# (trackpilot validate says where); `trackpilot plan optimise` repairs it
# (docs/planning.md).
plan: 1
name: Level 3 office floor, ceiling anchors (first draft)
site:
  boundary: [[0, 0], [30, 0], [30, 20], [0, 20]]
  walls:
    - [[26, 0], [26, 4], [30, 4]]        # server room partition
  wall_thickness: 0.12
  obstacles:
    - {name: column A1, polygon: [[5.8, 4.8], [6.2, 4.8], [6.2, 5.2], [5.8, 5.2]]}
    - {name: column A2, polygon: [[11.8, 4.8], [12.2, 4.8], [12.2, 5.2], [11.8, 5.2]]}
    - {name: column A3, polygon: [[17.8, 4.8], [18.2, 4.8], [18.2, 5.2], [17.8, 5.2]]}
    - {name: column A4, polygon: [[23.8, 4.8], [24.2, 4.8], [24.2, 5.2], [23.8, 5.2]]}
    - {name: column B1, polygon: [[5.8, 9.8], [6.2, 9.8], [6.2, 10.2], [5.8, 10.2]]}
    - {name: column B2, polygon: [[11.8, 9.8], [12.2, 9.8], [12.2, 10.2], [11.8, 10.2]]}
    - {name: column B3, polygon: [[17.8, 9.8], [18.2, 9.8], [18.2, 10.2], [17.8, 10.2]]}
    - {name: column B4, polygon: [[23.8, 9.8], [24.2, 9.8], [24.2, 10.2], [23.8, 10.2]]}
    - {name: column C1, polygon: [[5.8, 14.8], [6.2, 14.8], [6.2, 15.2], [5.8, 15.2]]}
    - {name: column C2, polygon: [[11.8, 14.8], [12.2, 14.8], [12.2, 15.2], [11.8, 15.2]]}
    - {name: column C3, polygon: [[17.8, 14.8], [18.2, 14.8], [18.2, 15.2], [17.8, 15.2]]}
    - {name: column C4, polygon: [[23.8, 14.8], [24.2, 14.8], [24.2, 15.2], [23.8, 15.2]]}
    - {name: plasterboard stack, polygon: [[1.0, 17.0], [3.5, 17.0], [3.5, 18.2], [1.0, 18.2]]}
tolerance: 0.10                        # ceiling hangers tolerate ±100 mm
start: {x: 2.0, y: 7.5, heading: 0}
route:
  # South corridor, eastwards.
  - line: 2.0
  - station: {id: S1, at: [4.0, 7.5], work: ceiling-anchors, duration: 240}
  - line: 5.0
  - station: {id: S2, at: [9.0, 7.5], work: ceiling-anchors, duration: 240}
  - line: 6.0
  - station: {id: S3, at: [15.0, 7.5], work: ceiling-anchors, duration: 240}
  - line: 1.2
  # Up past column B3 into the north corridor, then back to N1.
  - turn: left
  - line: 1.7
  - turn: left
  - line: -3.0
  - station: {id: N1, at: [19.5, 12.5], heading: 180, work: ceiling-anchors, duration: 240}
  - line: 4.5
  - station: {id: N2, at: [15.0, 12.5], work: ceiling-anchors, duration: 240}
  - line: 6.0
  - station: {id: N3, at: [9.0, 12.5], work: ceiling-anchors, duration: 240}
  - line: 5.0
  - station: {id: N4, at: [4.0, 12.5], work: ceiling-anchors, duration: 240}
