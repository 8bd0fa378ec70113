# expect: 2 missing the required key 'route' (or 'stations'
plan: 1
name: Nothing to do
site:
  boundary: [[0, 0], [20, 0], [20, 10], [0, 10]]
start: {x: 2, y: 2, heading: 0}
