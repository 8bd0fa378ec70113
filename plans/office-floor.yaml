# An office floor of a new building, level 3: anchor holes for the suspended ceiling
# along the two corridors between the column rows. Columns 0.4 m x 0.4 m on a 6 m x 5 m
# grid; a partition wall closes the server room in the south-east corner.
plan: 1
name: Level 3 office floor, ceiling anchors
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
  # What the robot can measure to correct the estimate (landmark checks): the outer
  # walls' faces and the surveyor's target plates on the columns, facing the corridors.
  landmarks:
    - {id: wall-S, face: [[0, 0], [26, 0]]}
    - {id: wall-W, face: [[0, 0], [0, 20]]}
    - {id: wall-N, face: [[0, 20], [30, 20]]}
    - {id: wall-E, face: [[30, 4], [30, 20]]}
    - {id: A1, mark: [6.0, 5.2]}
    - {id: A2, mark: [12.0, 5.2]}
    - {id: A3, mark: [18.0, 5.2]}
    - {id: A4, mark: [24.0, 5.2]}
    - {id: B1s, mark: [6.0, 9.8]}
    - {id: B2s, mark: [12.0, 9.8]}
    - {id: B3s, mark: [18.0, 9.8]}
    - {id: B4s, mark: [24.0, 9.8]}
    - {id: B1n, mark: [6.0, 10.2]}
    - {id: B2n, mark: [12.0, 10.2]}
    - {id: B3n, mark: [18.0, 10.2]}
    - {id: B4n, mark: [24.0, 10.2]}
    - {id: C1, mark: [6.0, 14.8]}
    - {id: C2, mark: [12.0, 14.8]}
    - {id: C3, mark: [18.0, 14.8]}
    - {id: C4, mark: [24.0, 14.8]}
tolerance: 0.10                        # ceiling hangers tolerate ±100 mm
robot:                               # the arm's work envelope, checked at each station
  reach: 0.9
  base: [0.5, 0]                     # m ahead of the vehicle's reference point, m left
start: {x: 2.0, y: 7.5, heading: 0}
route:
  # South corridor, eastwards.
  - line: 2.0
  - station: {id: S1, at: [4.0, 7.5], work: ceiling-anchors, duration: 240}
  - line: 5.0
  - station: {id: S2, at: [9.0, 7.5], work: ceiling-anchors, duration: 240}
  - line: 6.0
  - station: {id: S3, at: [15.0, 7.5], work: ceiling-anchors, duration: 240}
  - line: 4.2
  # Up between columns A3/A4 and B3/B4 into the north corridor, heading west.
  - turn: left
  - line: 1.7
  - turn: left
  - station: {id: N1, at: [19.5, 12.5], heading: 180, work: ceiling-anchors, duration: 240}
  - line: 4.5
  - station: {id: N2, at: [15.0, 12.5], work: ceiling-anchors, duration: 240}
  - line: 6.0
  - station: {id: N3, at: [9.0, 12.5], work: ceiling-anchors, duration: 240}
  - line: 5.0
  - station: {id: N4, at: [4.0, 12.5], work: ceiling-anchors, duration: 240}
