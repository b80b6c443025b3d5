# The paper's arm with every mass, inertia, stiffness, motor inertia and damping, and the
# pulse, multiplied by 100 (1000 kg): (13)-(14) times 100, the same motion.
name: paper_x100
arm: {m1: 600, m2: 400, l1: 0.3, l2: 0.3, lc1: 0.15, lc2: 0.15, I1: 4.5, I2: 3, k1: 1.500000e+05, k2: 1.200000e+05, b1: 5, b2: 5, J1: 10, J2: 10, g: 9.81}
disturbance:
  # the paper's 100 N m, 10 ms pulse at 2.3 s: times 100
  amplitude: 10000.0
  start: 2.3
  duration: 0.01
