# gripperd over CAN against `gripperd node` (the software gripper) on SocketCAN vcan0.
# Both processes read this file: gripperd uses hal.can, the node uses hal.can and hal.sim.
#   sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0
#   gripperd node --config config/vcan.yaml &  gripperd run --config config/vcan.yaml
# Every key is documented in config/README.md.

control:
  rate_hz: 1000            # classic CAN at 1 Mbit/s fits up to 1214 Hz at 70 % load

hal:
  backend: can
  can:
    interface: socketcan
    channel: vcan0
    layout: classic
    bitrate: 1000000
  sim:                     # the node's plant: the same non-idealities as config/sim.yaml
    seed: 1
    coil_gain_error_max: 0.3
    actuator_lag_s: 0.001
    dead_time_ticks: 1
    lvdt_noise_m: 2.0e-6
    initial_pose_deg: [[10, 0], [10, 120], [10, 240]]

control_socket:            # for gripperctl on a bench; the installed service uses /run/gripperd
  path: /tmp/gripperd-vcan.sock
  group: null
  mode: 0600

record:
  directory: out/records
