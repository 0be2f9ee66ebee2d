# gripperd over CAN against `gripperd node` (the software gripper) on SocketCAN vcan0.
# Both processes read this file: gripperd uses hal.can, the node uses hal.can and hal.sim.
#   sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0
#   gripperd node --config config/vcan.yaml &  gripperd run --config config/vcan.yaml
# Every key is documented in config/README.md.
#
# The bench this is for: a Linux machine with SocketCAN and two free cores, one for
# gripperd (sleep_spin busy-waits the last 500 us of each 1 ms tick) and one for the node.
# Not the User-Mode-Linux VM of `make hil` (one slow CPU, ~20 us system calls): there
# a tick's round trip to the node takes 1.3-1.9 ms (p99 ~10 ms), so this file latches an
# overrun fault within a second.  Use config/vcan-vm.yaml there (the HIL suite does).

control:
  rate_hz: 1000            # classic CAN at 1 Mbit/s fits up to 1214 Hz at 70 % load
  # The integral term: the best variant measured at 1 kHz with LVDT noise and coil gains
  # +-30 % (docs/benchmarks.md, *Controller defaults*): the step's steady RMS 0.26 deg
  # (0.24-0.30 over seeds 1-10) against 0.42 (0.31-0.57) without it, settled by 0.14 s
  # against 0.44 s; the circle 0.26 against 0.36 deg.  integral_gain_per_s2: 0 is the
  # paper's exact law (Eq. 14).
  integral_gain_per_s2: 400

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
  path: /tmp/gripperd-vcan/control.sock   # gripperd makes the directory private (0700)
  group: null
  mode: 0600

record:
  directory: out/records
