# An 8.9 kg arm drawn at random (5.47 kg and 3.45 kg links of 0.51 m and 0.47 m) whose elbow
# motor is heavy: J2 = 0.91 kg m^2, 57 rad/s against its spring (107 rad/s at the shoulder).
# The improved law's motor loops are capped at 3 times that frequency (docs/arm.md).
name: slow_motor
arm: {m1: 5.4653, m2: 3.4494, l1: 0.50706, l2: 0.46763, lc1: 0.33814, lc2: 0.25799,
      I1: 0.1171, I2: 0.062858, k1: 4198.1, k2: 2924.6, b1: 0.10879, b2: 0.10879,
      J1: 0.36853, J2: 0.91012, g: 9.81}
disturbance:
  # the paper's 100 N m, 10 ms pulse at 2.3 s, scaled by this arm's largest gravity torque
  # (stretched out horizontally) over the paper arm's: 100 x 44.0 / 26.49
  amplitude: 166.18
  start: 2.3
  duration: 0.01
