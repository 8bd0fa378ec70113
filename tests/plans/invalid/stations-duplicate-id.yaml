# expect: 9 station id 'A' is used twice
plan: 1
name: Twice
site:
  boundary: [[0, 0], [20, 0], [20, 10], [0, 10]]
start: {x: 2, y: 2, heading: 0}
stations:
  - {id: A, at: [8, 2]}
  - {id: A, at: [12, 2]}
