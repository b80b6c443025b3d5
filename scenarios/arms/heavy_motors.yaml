# The paper's arm with motors ten times heavier (J = 1 kg m^2: 39 rad/s against 122): both
# laws stay stable and neither keeps its torque within 300 N m.
name: heavy_motors
arm: {m1: 6, m2: 4, l1: 0.3, l2: 0.3, lc1: 0.15, lc2: 0.15, I1: 0.045, I2: 0.03, k1: 1500, k2: 1200, b1: 0.05, b2: 0.05, J1: 1, J2: 1, g: 9.81}
disturbance:
  # the paper's 100 N m, 10 ms pulse at 2.3 s: as on the paper's arm
  amplitude: 100.0
  start: 2.3
  duration: 0.01
