# A real vehicle's CANopen wiring: copy this file, fill in what your vehicle has, and
# check it with `trackpilot vehicle probe --config YOUR.yaml` before the first run
# (docs/hardware.md, "Commissioning"). Lines marked CHANGE are the ones that differ
# from vehicle to vehicle.
vehicle-config: 1

bus:
  interface: socketcan        # CHANGE: python-can's interface: socketcan, pcan, kvaser, ixxat, ...
  channel: can0               # CHANGE: can0 (socketcan), PCAN_USBBUS1 (pcan), 0 (kvaser)
  bitrate: 250000             # CHANGE: the bus's bitrate (125000, 250000, 500000, 1000000)

host:
  node-id: 127                # the host's heartbeat goes out on COB-ID 0x700 + this
  heartbeat: 0.1              # s between the host's heartbeats

encoders:
  counts-per-turn: 4096       # measuring units per revolution (6001h): configure refuses others
  left:
    node-id: 2                # CHANGE: the left track's encoder
    tpdo: 1                   # which TPDO (1-4) carries its position (6004h) on every SYNC
    direction: cw             # CHANGE: cw or ccw: the way that counts up when the track goes forward
    # identity:               # optional: refuse another device at this node id
    #   vendor-id: 0x00000000
    #   product-code: 0x00000000
  right:
    node-id: 3                # CHANGE
    tpdo: 1
    direction: ccw            # CHANGE: mounted mirror-image to the left, usually

io-module:
  node-id: 1                  # CHANGE: the CiA 401 I/O module
  tpdo: 1                     # carries digital inputs 6000h sub 1 and the gyro 6401h
  rpdo: 1                     # carries the valves 6411h and the legs 6200h sub 1
  gyro-channel: 1             # CHANGE: analog input (6401h sub-index) the gyro is wired to
  valve-channels: {left: 1, right: 2}          # CHANGE: analog outputs (6411h sub-indices)
  input-volts-per-count: 0.00030517578125      # CHANGE: the module's scaling (here ±10 V / ±32768)
  output-volts-per-count: 0.00030517578125
  inputs: {estop-closed: 0, legs-up: 1, legs-down: 2}   # CHANGE: input bits of 6000h sub 1
  outputs: {legs-lower: 0, legs-raise: 1}               # CHANGE: output bits of 6200h sub 1
  comms-loss: pre-operational # NMT state on losing the host (1029h): pre-operational or stopped
  heartbeat-timeout: 0.3      # s: the module's consumer heartbeat (1016h) on the host
  # identity:
  #   vendor-id: 0x00000000
  #   product-code: 0x00000000

timing:
  read-deadline: 0.01         # s a read waits for its SYNC's frames (at most 0.04)
  sdo-timeout: 0.5            # s an SDO answer may take during configure
  node-heartbeat: 0.1         # s: each node's heartbeat (1017h), written at configure
  node-heartbeat-timeout: 0.3 # s without a node's heartbeat: the vehicle stops
