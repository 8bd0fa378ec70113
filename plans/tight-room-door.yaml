# A plant room behind a 2.2 m door on level 1: brackets for the ventilation unit on the
# room's ceiling. The room is 4 m deep and 6 m wide, too small to turn in: the vehicle
# turns into the door from the lobby, drives in, works, and reverses out to the lobby.
plan: 1
name: Level 1 plant room, ventilation brackets
site:
  boundary: [[0, 0], [20, 0], [20, 6], [12, 6], [12, 10], [6, 10], [6, 6], [0, 6]]
  walls:
    - [[6, 6], [7.95, 6]]            # lobby wall west of the door
    - [[10.15, 6], [12, 6]]          # lobby wall east of the door
  wall_thickness: 0.2
  obstacles:
    - {name: riser duct, polygon: [[11.2, 8.6], [12.0, 8.6], [12.0, 10.0], [11.2, 10.0]]}
  # Wall faces the robot can measure to correct the estimate (landmark checks).
  landmarks:
    - {id: room-back, face: [[6, 10], [11.2, 10]]}
    - {id: room-west, face: [[6, 6.1], [6, 10]]}
    - {id: room-east, face: [[12, 6.1], [12, 8.6]]}
    - {id: lobby-S, face: [[0, 0], [20, 0]]}
    - {id: lobby-E, face: [[20, 0], [20, 6]]}
    - {id: lobby-W, face: [[0, 0], [0, 6]]}
tolerance: 0.05
robot:                               # the arm's work envelope, checked at each station
  reach: 0.9
  base: [0.5, 0]                     # m ahead of the vehicle's reference point, m left
start: {x: 2.0, y: 2.5, heading: 0}
route:
  - line: 5.25
  - turn: left                     # into the door, ends at (9.05, 4.0) heading north
  - line: 4.2
  - station: {id: P1, at: [9.05, 8.2], heading: 90, work: bracket-set, duration: 420}
  - line: -1.6
  - station: {id: P2, at: [9.05, 6.6], work: bracket-set, duration: 420}
  - line: -4.6                     # back out into the lobby
  - turn: right
  - line: 4.0
  - station: {id: L1, at: [14.55, 3.8], heading: 0, work: bracket-set, duration: 300}
