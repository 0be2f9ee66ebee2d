# Holding the straight finger (alpha = 0, the rest pose): from 2 deg off, to the centre and
# hold it there.  The benchmarks' fourth scenario (bench/bench_quality.py); the polar
# coordinates are singular at the centre.
duration_s: 0.6
mode: closed_loop
initial_pose_deg: [[2, 0], [2, 120], [2, 240]]
events:
  - {t_s: 0.0, finger: all, alpha_deg: 0, phi_deg: 0}
