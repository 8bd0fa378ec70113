# The simulated CANopen devices' wiring: what `trackpilot vehicle serve --io canopen-sim`
# and `trackpilot vehicle probe --io canopen-sim` use. Every key is explained in
# docs/hardware.md; config/canopen-vehicle.template.yaml is the commented template for
# a real vehicle.
vehicle-config: 1
bus:
  interface: virtual          # python-can's in-process bus
  channel: trackpilot-sim
host:
  node-id: 127
  heartbeat: 0.1              # s
encoders:
  counts-per-turn: 4096       # the paper's 12-bit absolute encoders
  left:
    node-id: 2
    tpdo: 1
    direction: cw             # the left shaft turns clockwise going forward
  right:
    node-id: 3
    tpdo: 1
    direction: ccw            # mounted mirror-image: counter-clockwise counts up
io-module:
  node-id: 1
  tpdo: 1                     # digital inputs and the gyro, on every SYNC
  rpdo: 1                     # both valves and the legs
  gyro-channel: 1
  valve-channels: {left: 1, right: 2}
  input-volts-per-count: 0.00030517578125    # ±10 V over ±32768
  output-volts-per-count: 0.00030517578125
  inputs: {estop-closed: 0, legs-up: 1, legs-down: 2}
  outputs: {legs-lower: 0, legs-raise: 1}
  comms-loss: pre-operational
  heartbeat-timeout: 0.3      # s without the host's heartbeat: outputs to 0 V
timing:
  read-deadline: 0.02         # s a read waits for its SYNC's frames
  sdo-timeout: 0.5
  node-heartbeat: 0.1
  node-heartbeat-timeout: 0.3
