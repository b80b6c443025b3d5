# A 100 kg arm (60 kg and 40 kg uniform links of 1.0 m and 0.8 m): springs that deflect as
# much under gravity as the paper arm's (844 and 157 N m of gravity torque), motors of 5 and
# 2 kg m^2 reflected (assumed).
name: heavy100
arm: {m1: 60, m2: 40, l1: 1, l2: 0.8, lc1: 0.5, lc2: 0.4, I1: 5, I2: 2.13333, k1: 50000, k2: 32000, b1: 5, b2: 3, J1: 5, J2: 2, g: 9.81}
disturbance:
  # the paper's 100 N m, 10 ms pulse at 2.3 s: scaled by its largest gravity torque, 100 x 843.7 / 26.49
  amplitude: 3185.0
  start: 2.3
  duration: 0.01
