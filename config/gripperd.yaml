# gripperd on the gripper computer: the template of /etc/gripperd/gripperd.yaml
# (systemd/README.md installs it).  Every key is documented in config/README.md; check the
# file with `gripperd check-config /etc/gripperd/gripperd.yaml`.

control:
  rate_hz: 1000            # classic CAN at 1 Mbit/s fits up to 1214 Hz at 70 % load
  # The integral term: the best variant measured at 1 kHz with LVDT noise and coil gains
  # +-30 % (docs/benchmarks.md, *Controller defaults*): the step's steady RMS 0.26 deg
  # (0.24-0.30 over seeds 1-10) against 0.42 (0.31-0.57) without it, settled by 0.14 s
  # against 0.44 s; the circle 0.26 against 0.36 deg.  integral_gain_per_s2: 0 is the
  # paper's exact law (Eq. 14).
  integral_gain_per_s2: 400

daemon:
  start_enabled: false     # coils off after every start until an operator's `gripperctl enable`

hal:
  backend: can
  can:
    interface: socketcan
    channel: can0          # brought up by systemd-networkd (systemd/80-can0.network)
    layout: classic
    bitrate: 1000000

control_socket:            # gripperctl talks to this; only gripperd-operators may connect
  path: /run/gripperd/control.sock    # in the unit's RuntimeDirectory=
  group: gripperd-operators
  mode: 0660

record:
  directory: /var/lib/gripperd/records  # the unit's StateDirectory=; files 0640, group operators

realtime:
  sched_fifo_priority: 80  # the unit grants LimitRTPRIO=90
  lock_memory: true        # the unit grants LimitMEMLOCK=infinity

loop:
  sleep: sleep             # SCHED_FIFO wakes on time; spinning a whole period would starve the CPU
