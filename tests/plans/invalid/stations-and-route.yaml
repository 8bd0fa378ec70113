# expect: 9 has both a route and stations
plan: 1
name: Both
site:
  boundary: [[0, 0], [20, 0], [20, 10], [0, 10]]
start: {x: 2, y: 2, heading: 0}
route:
  - line: 3
stations:
  - {id: A, at: [8, 2]}
