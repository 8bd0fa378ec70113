# expect: 7 gives 1 stations by coordinates but no route
plan: 1
name: Not routed yet
site:
  boundary: [[0, 0], [20, 0], [20, 10], [0, 10]]
start: {x: 2, y: 2, heading: 0}
stations:
  - {id: A, at: [8, 2], heading: 90}
