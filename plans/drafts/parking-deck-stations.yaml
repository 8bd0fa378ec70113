# A parking deck, level -1: drainage sleeves at ten points between the columns. The
# stations are given by their coordinates only (`stations:`); `trackpilot plan route`
# makes the route of lines and 90° turns through them (docs/planning.md):
#   trackpilot plan route plans/drafts/parking-deck-stations.yaml -o parking-deck.yaml
# Columns 0.5 m x 0.5 m on an 8 m x 6 m grid; the ramp's walls close the north-east.
plan: 1
name: Parking deck -1, drainage sleeves
site:
  boundary: [[0, 0], [40, 0], [40, 24], [0, 24]]
  walls:
    - [[30, 18], [30, 24]]             # ramp, west wall
    - [[30, 18], [36, 18]]             # ramp, south wall
  obstacles:
    - {name: column 1/A, polygon: [[7.75, 5.75], [8.25, 5.75], [8.25, 6.25], [7.75, 6.25]]}
    - {name: column 2/A, polygon: [[15.75, 5.75], [16.25, 5.75], [16.25, 6.25], [15.75, 6.25]]}
    - {name: column 3/A, polygon: [[23.75, 5.75], [24.25, 5.75], [24.25, 6.25], [23.75, 6.25]]}
    - {name: column 4/A, polygon: [[31.75, 5.75], [32.25, 5.75], [32.25, 6.25], [31.75, 6.25]]}
    - {name: column 1/B, polygon: [[7.75, 11.75], [8.25, 11.75], [8.25, 12.25], [7.75, 12.25]]}
    - {name: column 2/B, polygon: [[15.75, 11.75], [16.25, 11.75], [16.25, 12.25], [15.75, 12.25]]}
    - {name: column 3/B, polygon: [[23.75, 11.75], [24.25, 11.75], [24.25, 12.25], [23.75, 12.25]]}
    - {name: column 4/B, polygon: [[31.75, 11.75], [32.25, 11.75], [32.25, 12.25], [31.75, 12.25]]}
    - {name: column 1/C, polygon: [[7.75, 17.75], [8.25, 17.75], [8.25, 18.25], [7.75, 18.25]]}
    - {name: column 2/C, polygon: [[15.75, 17.75], [16.25, 17.75], [16.25, 18.25], [15.75, 18.25]]}
    - {name: column 3/C, polygon: [[23.75, 17.75], [24.25, 17.75], [24.25, 18.25], [23.75, 18.25]]}
    - {name: pump sump, polygon: [[36, 2], [38.5, 2], [38.5, 4], [36, 4]]}
tolerance: 0.05
start: {x: 3.0, y: 3.0, heading: 0}
stations:
  - {id: D1, at: [12.0, 3.0], heading: 0, work: core-drill, duration: 300}
  - {id: D7, at: [28.0, 15.0], work: core-drill, duration: 300}
  - {id: D2, at: [20.0, 3.0], heading: 0, work: core-drill, duration: 300}
  - {id: D8, at: [20.0, 15.0], work: core-drill, duration: 300}
  - {id: D3, at: [28.0, 3.0], work: core-drill, duration: 300}
  - {id: D9, at: [12.0, 15.0], work: core-drill, duration: 300}
  - {id: D4, at: [36.0, 9.0], work: core-drill, duration: 300}
  - {id: D10, at: [4.0, 21.0], work: core-drill, duration: 300}
  - {id: D5, at: [28.0, 9.0], work: core-drill, duration: 300}
  - {id: D6, at: [20.0, 9.0], work: core-drill, duration: 300}
