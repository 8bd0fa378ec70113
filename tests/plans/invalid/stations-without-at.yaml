# expect: 8 stations item 1 is missing the required key 'at'
plan: 1
name: No coordinates
site:
  boundary: [[0, 0], [20, 0], [20, 10], [0, 10]]
start: {x: 2, y: 2, heading: 0}
stations:
  - {id: A, heading: 0}
