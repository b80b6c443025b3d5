# A Franka Emika Panda with flexible joints: the paper's experiment on a 7-DOF arm.
#
# The links are example-robot-data's panda.urdf (the fingers welded shut, the free base
# welded to the world); each joint is a harmonic drive: a spring between a motor and its
# link. The paper's scenario is scaled to this arm:
# - the motion: 2 s, rest to rest, between two poses inside the joint limits (a reach
#   from the file's "ready" pose);
# - the disturbance: the paper's 10 ms pulse at 2.3 s, per joint its 100 N m times the
#   joint's largest gravity torque over the paper arm's largest (26.48 N m), so that it
#   pushes each joint as hard, against gravity, as the paper's pushes its arm;
# - the five plants of `fjr paper` (nominal, mass and stiffness x1.2 and x0.8).
name: panda
controller: proposed
arm:
  model: package://example-robot-data/robots/panda_description/urdf/panda.urdf
  joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6,
           panda_joint7]
  weld: {panda_finger_joint1: 0.0, panda_finger_joint2: 0.0}
  # N m/rad: the order of the torsional stiffness Harmonic Drive publishes for component
  # sets of the sizes such an arm carries (about 1e4 N m/rad for the larger drives of
  # joints 1-4, a third of it for the small wrist drives); our assumption, to be replaced
  # by an arm's measured values.
  stiffness: [15000.0, 15000.0, 15000.0, 15000.0, 5000.0, 5000.0, 5000.0]
  # kg m^2, reflected through the gearbox: a rotor of 2e-5 kg m^2 (joints 1-4) or 5e-6
  # kg m^2 (5-7) through a 100:1 harmonic drive (J = rotor x 100^2); our assumption.
  motor_inertia: [0.2, 0.2, 0.2, 0.2, 0.05, 0.05, 0.05]
  # N m s/rad, motor side: the file's joint damping is 0.003; a motor's viscous friction
  # through the gearbox is of order 0.1 (our assumption)
  damping: 0.1
trajectory:
  q0: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
  qf: [0.5, -0.3, 0.3, -1.8, 0.3, 1.9, 1.2]
  duration: 2.0
disturbance:
  amplitude: 100.0
  start: 2.3
  duration: 0.01
  shape: pulse
  joints: [0, 1, 2, 3, 4, 5, 6]
  # the largest gravity torque of each joint over the arm's joint limits (N m: 0, 56.89,
  # 30.33, 23.38, 2.78, 2.86, 0.03; joint 1 turns about the vertical) over 26.48 N m
  weights: [0.0, 2.1484, 1.1454, 0.8829, 0.105, 0.108, 0.0011]
t_end: 4.0
