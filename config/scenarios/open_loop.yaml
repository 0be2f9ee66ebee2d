# Open loop: timed coil choices, for comparing the plant with recorded hardware traces.
# Short pulses: a finger coasts well past where its coil stops (finger 0 peaks near
# 29 deg after its 20 ms pulse), and the supervisor's envelope (reference.max_alpha_deg
# + supervisor.envelope_margin_deg, 35 deg by default) holds in open loop too.
duration_s: 0.4
mode: open_loop
initial_pose_deg: [[0, 0], [0, 0], [0, 0]]
events:
  - {t_s: 0.00, finger: 0, coil: 1}
  - {t_s: 0.02, finger: 0, coil: 0}
  - {t_s: 0.00, finger: 1, coil: 2}
  - {t_s: 0.02, finger: 1, coil: 3}
  - {t_s: 0.04, finger: 1, coil: 0}
  - {t_s: 0.00, finger: 2, coil: 0}
