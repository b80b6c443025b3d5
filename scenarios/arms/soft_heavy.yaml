# The 100 kg arm with springs ten times softer: link modes of 7 rad/s (38 on the paper's
# arm). The improved law's s-loop cannot reach its slow mode there: its rule refuses it.
name: soft_heavy
arm: {m1: 60, m2: 40, l1: 1, l2: 0.8, lc1: 0.5, lc2: 0.4, I1: 5, I2: 2.13333, k1: 5000, k2: 3000, b1: 5, b2: 3, J1: 5, J2: 2, g: 9.81}
disturbance:
  # the paper's 100 N m, 10 ms pulse at 2.3 s: scaled by its largest gravity torque, 100 x 843.7 / 26.49
  amplitude: 3185.0
  start: 2.3
  duration: 0.01
