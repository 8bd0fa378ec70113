# A production hall, ground floor: anchor holes for machine foundations on a 4 m grid,
# driven as a serpentine of three rows with U-turns at the ends. Two columns of the
# hall stand between the rows.
plan: 1
name: Hall 2 machine anchors, rows A-C
site:
  boundary: [[0, 0], [40, 0], [40, 16], [0, 16]]
  obstacles:
    - {name: column H1, polygon: [[13.8, 4.45], [14.2, 4.45], [14.2, 4.85], [13.8, 4.85]]}
    - {name: column H2, polygon: [[25.8, 7.75], [26.2, 7.75], [26.2, 8.15], [25.8, 8.15]]}
    - {name: pallet of anchors, polygon: [[1.0, 13.0], [2.2, 13.0], [2.2, 14.0], [1.0, 14.0]]}
  # What the robot can measure to correct the estimate (landmark checks): the hall's
  # wall faces and the surveyor's target plates on the long walls every 4 m.
  landmarks:
    - {id: wall-S, face: [[0, 0], [40, 0]]}
    - {id: wall-N, face: [[0, 16], [40, 16]]}
    - {id: wall-W, face: [[0, 0], [0, 16]]}
    - {id: wall-E, face: [[40, 0], [40, 16]]}
    - {id: S4, mark: [4, 0]}
    - {id: S8, mark: [8, 0]}
    - {id: S12, mark: [12, 0]}
    - {id: S16, mark: [16, 0]}
    - {id: S20, mark: [20, 0]}
    - {id: S24, mark: [24, 0]}
    - {id: S28, mark: [28, 0]}
    - {id: S32, mark: [32, 0]}
    - {id: S36, mark: [36, 0]}
    - {id: N4, mark: [4, 16]}
    - {id: N8, mark: [8, 16]}
    - {id: N12, mark: [12, 16]}
    - {id: N16, mark: [16, 16]}
    - {id: N20, mark: [20, 16]}
    - {id: N24, mark: [24, 16]}
    - {id: N28, mark: [28, 16]}
    - {id: N32, mark: [32, 16]}
    - {id: N36, mark: [36, 16]}
    # The surveyor's floor marks between the rows, every 4 m.
    - {id: F7a, mark: [7, 4.65]}
    - {id: F11a, mark: [11, 4.65]}
    - {id: F15a, mark: [15, 4.65]}
    - {id: F19a, mark: [19, 4.65]}
    - {id: F23a, mark: [23, 4.65]}
    - {id: F27a, mark: [27, 4.65]}
    - {id: F31a, mark: [31, 4.65]}
    - {id: F7b, mark: [7, 7.95]}
    - {id: F11b, mark: [11, 7.95]}
    - {id: F15b, mark: [15, 7.95]}
    - {id: F19b, mark: [19, 7.95]}
    - {id: F23b, mark: [23, 7.95]}
    - {id: F27b, mark: [27, 7.95]}
    - {id: F31b, mark: [31, 7.95]}
vehicle:
  clearance: 0.25                  # forklifts pass: keep a little more room
tolerance: 0.05
start: {x: 3.0, y: 3.0, heading: 0}
route:
  # Row A, eastwards.
  - line: 2.0
  - check: {landmarks: [F7b, S4]}  # plan optimise --accuracy: predicted p95 33 mm > 5 mm
  - station: {id: A1, at: [5.0, 3.0], work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F15a, S4]}  # plan optimise --accuracy: predicted p95 138 mm > 5 mm
  - station: {id: A2, at: [9.0, 3.0], work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F7a, S20]}  # plan optimise --accuracy: predicted p95 307 mm > 5 mm
  - station: {id: A3, at: [13.0, 3.0], work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F11a, S24]}  # plan optimise --accuracy: predicted p95 555 mm > 5 mm
  - station: {id: A4, at: [17.0, 3.0], work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F15a, S28]}  # plan optimise --accuracy: predicted p95 880 mm > 5 mm
  - station: {id: A5, at: [21.0, 3.0], work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F19a, S32]}  # plan optimise --accuracy: predicted p95 1278 mm > 5 mm
  - station: {id: A6, at: [25.0, 3.0], work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F23a, S36]}  # plan optimise --accuracy: predicted p95 1782 mm > 5 mm
  - station: {id: A7, at: [29.0, 3.0], work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F31b, S36]}  # plan optimise --accuracy: predicted p95 2379 mm > 5 mm
  - station: {id: A8, at: [33.0, 3.0], work: anchor-M16, duration: 90}
  # U-turn to row B: two left turns move 0.3 m east and 3.3 m north.
  - turn: left
  - turn: left
  - line: 4.3
  - check: {landmarks: [F27a, F31b]}  # plan optimise --accuracy: predicted p95 1714 mm > 5 mm
  - station: {id: B1, at: [29.0, 6.3], heading: 180, work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F19a, F31b]}  # plan optimise --accuracy: predicted p95 1100 mm > 5 mm
  - station: {id: B2, at: [25.0, 6.3], work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F15a, F27b]}  # plan optimise --accuracy: predicted p95 821 mm > 5 mm
  - station: {id: B3, at: [21.0, 6.3], work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F11a, F23b]}  # plan optimise --accuracy: predicted p95 1402 mm > 5 mm
  - station: {id: B4, at: [17.0, 6.3], work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F11a, F15b]}  # plan optimise --accuracy: predicted p95 2376 mm > 5 mm
  - station: {id: B5, at: [13.0, 6.3], work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F11a, F7b]}  # plan optimise --accuracy: predicted p95 3412 mm > 5 mm
  - station: {id: B6, at: [9.0, 6.3], work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F7b, S4]}  # plan optimise --accuracy: predicted p95 4577 mm > 5 mm
  - station: {id: B7, at: [5.0, 6.3], work: anchor-M16, duration: 90}
  # U-turn to row C: two right turns move 0.3 m west and 3.3 m north.
  - turn: right
  - turn: right
  - line: 0.3
  - check: {landmarks: [F7a, N4]}  # plan optimise --accuracy: predicted p95 4787 mm > 5 mm
  - station: {id: C1, at: [5.0, 9.6], heading: 0, work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F7a, N12]}  # plan optimise --accuracy: predicted p95 3560 mm > 5 mm
  - station: {id: C2, at: [9.0, 9.6], work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F11a, N16]}  # plan optimise --accuracy: predicted p95 2377 mm > 5 mm
  - station: {id: C3, at: [13.0, 9.6], work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F15a, N20]}  # plan optimise --accuracy: predicted p95 1538 mm > 5 mm
  - station: {id: C4, at: [17.0, 9.6], work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F19a, N24]}  # plan optimise --accuracy: predicted p95 2133 mm > 5 mm
  - station: {id: C5, at: [21.0, 9.6], work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F23a, N28]}  # plan optimise --accuracy: predicted p95 3491 mm > 5 mm
  - station: {id: C6, at: [25.0, 9.6], work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F27a, N32]}  # plan optimise --accuracy: predicted p95 5138 mm > 5 mm
  - station: {id: C7, at: [29.0, 9.6], work: anchor-M16, duration: 90}
  - line: 4.0
  - check: {landmarks: [F31a, N36]}  # plan optimise --accuracy: predicted p95 6954 mm > 5 mm
  - station: {id: C8, at: [33.0, 9.6], work: anchor-M16, duration: 90}
