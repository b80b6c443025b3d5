# The paper's arm with every mass, inertia, stiffness, motor inertia and damping, and the
# pulse, multiplied by 0.01 (0.1 kg): (13)-(14) times 0.01, the same motion.
name: paper_x0.01
arm: {m1: 0.06, m2: 0.04, l1: 0.3, l2: 0.3, lc1: 0.15, lc2: 0.15, I1: 0.00045, I2: 0.0003, k1: 15, k2: 12, b1: 0.0005, b2: 0.0005, J1: 0.001, J2: 0.001, g: 9.81}
disturbance:
  # the paper's 100 N m, 10 ms pulse at 2.3 s: times 0.01
  amplitude: 1.0
  start: 2.3
  duration: 0.01
