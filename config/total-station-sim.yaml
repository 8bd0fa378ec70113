# The simulated robotic total station's set-up (docs/instruments.md).
#
# `setup` is what trackpilot is told, as for a real instrument: a resection on three
# control points, from a rough idea of where the instrument stands and where its
# horizontal zero points. `simulated` is read only by `trackpilot sim total-station`:
# where the simulated instrument really stands (a little off the rough set-up, as
# on site), its noise, and its faults. The points suit every bundled plan: each
# site has its origin corner at (0, 0).
total-station: 1
setup:
  method: resection
  at: [0.5, 0.5]          # m, roughly: used to aim at the control points
  orientation: 0          # degrees: its N axis from the site's y axis, counter-clockwise
  control-points:
    - {name: CP1, at: [0.1, 2.9]}
    - {name: CP2, at: [12.0, 0.1]}
    - {name: CP3, at: [9.0, 2.9]}
  max-residual: 0.005     # m: a control point further off refuses the set-up
  sigma: 0.0015           # m, 1 sigma per axis given to the filter with each fix
  poll-rate: 10           # Hz: coordinate requests a second
  timeout: 2              # s: a request unanswered this long is a silent instrument
simulated:
  at: [0.512, 0.493]
  orientation: 3.2
  noise: 0.001            # m, 1 sigma per axis
  edm-lag: 0.03           # s: how old the tracking distance is when asked for
  lost-lock: []           # e.g. [{at: 120, for: 10}]: the prism hidden, vehicle seconds
  busy-every: 0           # every Nth coordinate request answers TMC_BUSY (0: never)
