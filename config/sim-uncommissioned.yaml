# gripperd on a simulated gripper that needs commissioning (issue 13): config/sim.yaml's
# settings, but the plant is built and wired wrong in known ways (hal.sim.fingers, see
# docs/design.md, "Wiring faults"), as a real gripper is on its first day:
#   finger 0: coils 1 and 2 swapped (channel 1 pushes bellow 2, channel 2 bellow 1), and
#             LVDT zero offsets of +30, -20 and +40 um;
#   finger 1: LVDTs 2 and 3 swapped, and its bellows 10 % stiffer than finger.bending_...;
#   finger 2: coil gains 1.3, 0.7, 1.0 and an LVDT offset of -50 um on channel 3.
# The controller is configured as for a correct gripper, so it does not hold finger 0
# (its simplex pushes the wrong way) nor finger 1 well.  `gripperctl calibrate zero`,
# `gripperctl calibrate wiring` and `gripperd identify` are meant to find all of this.
# Runs beside `make run`: its own control socket and record directory.
#   gripperd check-config config/sim-uncommissioned.yaml
#   gripperd run --config config/sim-uncommissioned.yaml

control:
  rate_hz: 2000            # one read -> control -> write per 500 us
  coordinates: tilt        # tilt (works through alpha = 0) | polar (the paper's form)
  c_per_s: 60              # sliding surface slope
  integral_gain_per_s2: 400  # as config/sim.yaml (0: the paper's exact law)

reference:
  # What the weakest coil leaves once commissioning has measured this gripper (finger 2's
  # 0.7 coil, finger 1's stiffer bellows): the load check refuses a calibration that
  # would not hold with more.
  max_accel_rad_s2: 20

estimator:
  kind: sosm               # the paper's sub-optimal second-order sliding-mode differentiator

hal:
  backend: sim
  sim:
    seed: 1
    coil_gain_errors:             # per finger, per physical coil channel (1 = nominal)
      - [1.0, 1.0, 1.0]
      - [1.0, 1.0, 1.0]
      - [1.3, 0.7, 1.0]
    actuator_lag_s: 0.001
    dead_time_ticks: 1
    lvdt_noise_m: 2.0e-6          # rms, at the linear motor
    initial_pose_deg: [[0, 0], [0, 0], [0, 0]]   # relaxed: calibrate zero starts here
    fingers:
      - coil_bellows: [2, 1, 3]               # channels 1 and 2 swapped
        lvdt_offset_m: [3.0e-5, -2.0e-5, 4.0e-5]
      - lvdt_bellows: [1, 3, 2]               # channels 2 and 3 swapped
        bending_stiffness_nm_per_rad: 0.165   # finger.bending_stiffness_nm_per_rad x 1.1
      - lvdt_offset_m: [0.0, 0.0, -5.0e-5]

log:
  status_interval_s: 5

daemon:
  start_enabled: false     # start with coils off; `gripperctl enable` arms the controller

control_socket:            # for gripperctl; beside make run's /tmp/gripperd-sim
  path: /tmp/gripperd-sim-uncommissioned/control.sock   # made private (0700)
  group: null              # no operators' group on a development machine
  mode: 0600               # only this user

record:
  directory: out/records-uncommissioned   # apart from config/sim.yaml's

calibration:
  file: out/calibration-uncommissioned.yaml   # what gripperctl calibrate measures of this one

supervisor:
  # A development machine shares its cores with editors, builds and gripperctl processes:
  # each start of one costs the spinning 2 kHz loop a few deadlines.
  max_overruns: 500
