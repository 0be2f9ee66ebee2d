# config/vcan.yaml for the User-Mode-Linux VM that `make hil` uses (VCAN_VM), the bench
# of this project's development and CI machines (their kernel has no CAN): the HIL suite
# (tests/hil) runs gripperd and the node on this file, changing only the socket and
# recording paths, the channel and the log format.  Every key is in config/README.md.
#
# The VM has one slow CPU shared by gripperd and the node, and ~20 us system calls: a
# tick's round trip through the node takes 1.3-1.9 ms at the median and ~10 ms at p99
# (measured, 250-1000 Hz, under the other work of a shared 2-core host), so no loop rate
# keeps its deadlines there; 1 kHz latched an overrun fault within a second, and 200 Hz
# within 30 s.  This profile is for protocol and behaviour, not timing: the node's plant
# and the controller advance one control period per SYNC, so control behaves as at 1 kHz
# on the bench (config/vcan.yaml), only slower in wall time.  Timing figures: bench/.

control:
  rate_hz: 1000            # the bench's rate: the same control, tick for tick
  # The integral term: the best variant measured at 1 kHz with LVDT noise and coil gains
  # +-30 % (docs/benchmarks.md, *Controller defaults*): the step's steady RMS 0.26 deg
  # (0.24-0.30 over seeds 1-10) against 0.42 (0.31-0.57) without it, settled by 0.14 s
  # against 0.44 s; the circle 0.26 against 0.36 deg.  integral_gain_per_s2: 0 is the
  # paper's exact law (Eq. 14).
  integral_gain_per_s2: 400

loop:
  sleep: sleep             # never spin: the node needs the VM's only CPU

hal:
  backend: can
  read_timeout_s: 0.1      # a round trip can take 10-50 ms when the host is busy
  can:
    interface: socketcan
    channel: vcan0
    layout: classic
    bitrate: 1000000
    command_timeout_s: 0.1 # the node would take a late tick for a lost gripperd
  sim:                     # the node's plant: the same non-idealities as config/sim.yaml
    seed: 1
    coil_gain_error_max: 0.3
    actuator_lag_s: 0.001
    dead_time_ticks: 1
    lvdt_noise_m: 2.0e-6
    initial_pose_deg: [[10, 0], [10, 120], [10, 240]]

supervisor:
  # Most deadlines are missed here (two of three at 1 kHz), so the schedule's limits can
  # mean nothing: the budget is every deadline of a minute (it would trip only if none at
  # all were kept), and a stall must last a whole second (the host's load stops the VM for
  # 0.1 s at times).  The schedule's checks are tested on sim.
  overrun_window_s: 60
  max_overruns: 60000
  max_stall_s: 1.0

daemon:
  # A command waits for the loop's next tick, and a reset for the node's answer to ESTOP
  # CLEAR: round trips of 10-50 ms here, and a busy host stops the VM for up to a second
  # (max_stall_s above), after which a command would be refused as not taken in time.
  command_timeout_s: 2.0
  reset_timeout_s: 3.0

control_socket:
  path: /tmp/gripperd-vcan-vm/control.sock   # gripperd makes the directory private (0700)
  group: null
  mode: 0600

record:
  directory: out/records
