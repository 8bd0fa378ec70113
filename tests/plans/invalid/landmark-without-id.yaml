# expect: 7 landmark 1 is missing the required key 'id'
plan: 1
name: Test room
site:
  boundary: [[0, 0], [20, 0], [20, 10], [0, 10]]
  landmarks:
    - {mark: [5, 5]}
start: {x: 2, y: 5, heading: 0}
route:
  - line: 6
