# A small valid plan for mission tests: three short stations, a turn and a reversal.
plan: 1
name: Small room
site:
  boundary: [[0, 0], [12, 0], [12, 8], [0, 8]]
  obstacles:
    - {name: pallet, polygon: [[9, 6.5], [10.5, 6.5], [10.5, 7.5], [9, 7.5]]}
tolerance: 0.20                     # wide enough that dead reckoning alone verifies every station
start: {x: 2, y: 2, heading: 0}
route:
  - line: 2.0
  - station: {id: A, at: [4, 2], work: drill, duration: 8}
  - line: 1.2
  - turn: left
  - line: 1.0
  - station: {id: B, work: drill, duration: 6}
  - line: -0.6
  - station: {id: C, work: sleeve, duration: 5}
