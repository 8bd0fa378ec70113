# A warehouse with two long racks: anchors for new rack uprights in the middle and
# the north aisles. The operator's way from the middle aisle to the north one turns
# into the east cross aisle too early, so the turn and the climb rub the end of the
# north rack. The route collides (trackpilot validate says where); `trackpilot plan
# optimise` moves the climb into the middle of the cross aisle (docs/planning.md).
plan: 1
name: Warehouse B, rack upright anchors (first draft)
site:
  boundary: [[0, 0], [30, 0], [30, 16], [0, 16]]
  obstacles:
    - {name: rack R1, polygon: [[4, 4], [26, 4], [26, 5], [4, 5]]}
    - {name: rack R2, polygon: [[4, 9], [26, 9], [26, 10], [4, 10]]}
tolerance: 0.05
start: {x: 2.0, y: 7.0, heading: 0}
route:
  - line: 6.0
  - station: {id: A1, at: [8.0, 7.0], work: anchor-uprights, duration: 180}
  - line: 12.0
  - station: {id: A2, at: [20.0, 7.0], work: anchor-uprights, duration: 180}
  - line: 4.8
  - turn: left                      # into the east cross aisle
  - line: 2.7
  - turn: left                      # into the north aisle, heading west
  - line: 5.1
  - station: {id: B1, at: [20.0, 13.0], heading: 180, work: anchor-uprights, duration: 180}
  - line: 12.0
  - station: {id: B2, at: [8.0, 13.0], work: anchor-uprights, duration: 180}
