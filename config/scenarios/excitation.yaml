# Open-loop excitation for `gripperd identify` (docs/identify.md): from rest, 50 ms of
# nothing (the LVDTs' zero), then every 0.45 s one pulse of one coil, each coil of each
# finger pulsed for 1.5, 3 and 6 ms (the short ones show the lag and the dead time, the
# free decays between them the stiffness and the damping), and at 4.1 s the three coils
# in turn, 2 ms each.  The strongest pulse (6 ms) swings a finger about 10 deg with the
# configured parameters and coil gains within 30 %, far inside the supervisor's envelope
# (reference.max_alpha_deg + supervisor.envelope_margin_deg, 35 deg by default).  Run it with
#   gripperd simulate --config C --scenario config/scenarios/excitation.yaml --out D \
#       --record D/excitation.csv
duration_s: 4.6
mode: open_loop
initial_pose_deg: [[0, 0], [0, 0], [0, 0]]
events:
  # finger 0: coils 1, 2, 3 in turn
  - {t_s: 0.050, finger: 0, coil: 1}
  - {t_s: 0.0515, finger: 0, coil: 0}
  - {t_s: 0.500, finger: 0, coil: 2}
  - {t_s: 0.5015, finger: 0, coil: 0}
  - {t_s: 0.950, finger: 0, coil: 3}
  - {t_s: 0.9515, finger: 0, coil: 0}
  - {t_s: 1.400, finger: 0, coil: 1}
  - {t_s: 1.4030, finger: 0, coil: 0}
  - {t_s: 1.850, finger: 0, coil: 2}
  - {t_s: 1.8530, finger: 0, coil: 0}
  - {t_s: 2.300, finger: 0, coil: 3}
  - {t_s: 2.3030, finger: 0, coil: 0}
  - {t_s: 2.750, finger: 0, coil: 1}
  - {t_s: 2.7560, finger: 0, coil: 0}
  - {t_s: 3.200, finger: 0, coil: 2}
  - {t_s: 3.2060, finger: 0, coil: 0}
  - {t_s: 3.650, finger: 0, coil: 3}
  - {t_s: 3.6560, finger: 0, coil: 0}
  - {t_s: 4.100, finger: 0, coil: 1}
  - {t_s: 4.102, finger: 0, coil: 2}
  - {t_s: 4.104, finger: 0, coil: 3}
  - {t_s: 4.106, finger: 0, coil: 0}
  # finger 1: coils 2, 3, 1 in turn
  - {t_s: 0.050, finger: 1, coil: 2}
  - {t_s: 0.0515, finger: 1, coil: 0}
  - {t_s: 0.500, finger: 1, coil: 3}
  - {t_s: 0.5015, finger: 1, coil: 0}
  - {t_s: 0.950, finger: 1, coil: 1}
  - {t_s: 0.9515, finger: 1, coil: 0}
  - {t_s: 1.400, finger: 1, coil: 2}
  - {t_s: 1.4030, finger: 1, coil: 0}
  - {t_s: 1.850, finger: 1, coil: 3}
  - {t_s: 1.8530, finger: 1, coil: 0}
  - {t_s: 2.300, finger: 1, coil: 1}
  - {t_s: 2.3030, finger: 1, coil: 0}
  - {t_s: 2.750, finger: 1, coil: 2}
  - {t_s: 2.7560, finger: 1, coil: 0}
  - {t_s: 3.200, finger: 1, coil: 3}
  - {t_s: 3.2060, finger: 1, coil: 0}
  - {t_s: 3.650, finger: 1, coil: 1}
  - {t_s: 3.6560, finger: 1, coil: 0}
  - {t_s: 4.100, finger: 1, coil: 2}
  - {t_s: 4.102, finger: 1, coil: 3}
  - {t_s: 4.104, finger: 1, coil: 1}
  - {t_s: 4.106, finger: 1, coil: 0}
  # finger 2: coils 3, 1, 2 in turn
  - {t_s: 0.050, finger: 2, coil: 3}
  - {t_s: 0.0515, finger: 2, coil: 0}
  - {t_s: 0.500, finger: 2, coil: 1}
  - {t_s: 0.5015, finger: 2, coil: 0}
  - {t_s: 0.950, finger: 2, coil: 2}
  - {t_s: 0.9515, finger: 2, coil: 0}
  - {t_s: 1.400, finger: 2, coil: 3}
  - {t_s: 1.4030, finger: 2, coil: 0}
  - {t_s: 1.850, finger: 2, coil: 1}
  - {t_s: 1.8530, finger: 2, coil: 0}
  - {t_s: 2.300, finger: 2, coil: 2}
  - {t_s: 2.3030, finger: 2, coil: 0}
  - {t_s: 2.750, finger: 2, coil: 3}
  - {t_s: 2.7560, finger: 2, coil: 0}
  - {t_s: 3.200, finger: 2, coil: 1}
  - {t_s: 3.2060, finger: 2, coil: 0}
  - {t_s: 3.650, finger: 2, coil: 2}
  - {t_s: 3.6560, finger: 2, coil: 0}
  - {t_s: 4.100, finger: 2, coil: 3}
  - {t_s: 4.102, finger: 2, coil: 1}
  - {t_s: 4.104, finger: 2, coil: 2}
  - {t_s: 4.106, finger: 2, coil: 0}
