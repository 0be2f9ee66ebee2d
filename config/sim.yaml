# gripperd on the simulated gripper: the configuration `make run` uses.
# Every key is optional and documented in config/README.md (generated from the code).
# Check a file with: gripperd check-config config/sim.yaml

control:
  rate_hz: 2000            # one read -> control -> write per 500 us
  coordinates: tilt        # tilt (works through alpha = 0) | polar (the paper's form)
  c_per_s: 60              # sliding surface slope
  # The integral term: the best variant measured with LVDT noise and coil gains +-30 %
  # (docs/benchmarks.md, *Controller defaults*): the step's steady RMS 0.10 deg
  # (0.09-0.11 over seeds 1-10) against 0.23 (0.16-0.32) without it; the circle 0.10
  # against 0.18 deg.  integral_gain_per_s2: 0 is the paper's exact law (Eq. 14).
  integral_gain_per_s2: 400

estimator:
  kind: sosm               # the paper's sub-optimal second-order sliding-mode differentiator

hal:
  backend: sim
  sim:
    seed: 1
    coil_gain_error_max: 0.3      # each coil's gain drawn in [0.7, 1.3]
    actuator_lag_s: 0.001
    dead_time_ticks: 1
    lvdt_noise_m: 2.0e-6          # rms, at the linear motor
    initial_pose_deg: [[10, 0], [10, 120], [10, 240]]

log:
  status_interval_s: 5

daemon:
  start_enabled: false     # start with coils off; `gripperctl enable` arms the controller

control_socket:            # for gripperctl; the installed service uses /run/gripperd
  path: /tmp/gripperd-sim/control.sock   # gripperd makes /tmp/gripperd-sim private (0700)
  group: null              # no operators' group on a development machine
  mode: 0600               # only this user

record:
  directory: out/records   # `gripperctl record` files, relative to the working directory

supervisor:
  # A development machine shares its cores with editors, builds and gripperctl processes:
  # each start of one costs the spinning 2 kHz loop a few deadlines.  The gripper
  # computer (config/gripperd.yaml) keeps the default budget.
  max_overruns: 500
