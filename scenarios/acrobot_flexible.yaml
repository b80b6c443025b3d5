# Drake's Acrobot (the URDF shipped with the drake wheel) as a flexible-joint arm,
# both joints driven through a spring by a motor (issue 14, "Bring your own arm").
#
# `arm:` (fjr_drake/scenario/arm.py, `ArmSpec`; docs/arm.md) has two forms:
#   - `model:` (a URDF/SDFormat path or a package:// URL, resolved through Drake's
#     package map) plus the values a file cannot give, as below;
#   - or every field of ArmParams (m1, m2, l1, l2, lc1, lc2, I1, I2, k1, k2, b1, b2,
#     J1, J2, g) and no `model:`.
# The controller constants the file does not give (Lambda, alpha, k1, the baseline's
# omega) come from the tuning rules applied to this arm, and the H-infinity design is
# computed for it and cached (docs/tuning.md, docs/arm.md).
# fjr_drake.systems.arm_file.load_arm_model reads the rest from the file: masses,
# lengths, centres of mass, inertias about the joint axes, joint damping, gravity, the
# angle map q_file = offset + sign * q. For this file: m1 = m2 = 1 kg, l1 = 1 m,
# lc1 = 0.5 m, lc2 = 1 m, I1 = 0.083, I2 = 0.33 kg m^2, b1 = b2 = 0.1 N m s/rad (the
# file's link-side joint damping, taken as the motors'), g = 9.81 m/s^2; its zero pose
# hangs straight down: q_file = [pi/2 + q1, q2].
name: acrobot_flexible
arm:
  model: package://drake/examples/acrobot/Acrobot.urdf
  # N m/rad. A URDF cannot state a joint's stiffness. Chosen so that holding the arm
  # horizontal deflects the springs as much as the paper's arm: G(0) = [24.5, 9.81] N m
  # here against [26.5, 5.89] N m there, so 1400 and 2000 give 1.0 and 0.28 degrees,
  # the paper's arm's 1.0 and 0.28 degrees at 1500 and 1200.
  stiffness: [1400.0, 2000.0]
  # kg m^2, the motors' rotor inertia reflected through the gearbox (J = rotor x
  # ratio^2). The file has no drake:rotor_inertia (and the shoulder no actuator at all).
  # Assumed: a few 1e-5 kg m^2 of rotor behind a reduction of order 100:1, about 6 % of
  # link 1's and 8 % of link 2's inertia about their joints (4.66 and 1.33 kg m^2,
  # stretched out), so that the motor-side frequency sqrt(k / J) (68 and 141 rad/s)
  # stays 3.6 to 3.9 times the link-side one, sqrt(k / M_ii) (17 and 39 rad/s).
  motor_inertia: [0.3, 0.1]
  # link 2's tip: the file's "hand" frame, 2.1 m below the elbow (the visual cylinder,
  # which l2 comes from without a tip frame, ends at 2.05 m)
  tip_frame: hand
  # optional: damping: [b1, b2] (motor side) replaces the file's joint damping;
  # gravity: [0.0, 0.0, -9.81] (the file's world frame, Drake's default); l2 (m) when
  # the file has neither a tip frame nor geometry; tolerance: 1.0e-03 (relative).
# The paper's scenario (docs/paper.md) scaled to this arm.
controller: proposed
trajectory:
  # the package's angles (q = 0 horizontal): from hanging straight down to the paper's
  # final geometry, link 1 horizontal and link 2 hanging down (the paper: q = (pi, pi/2),
  # here (0, -pi/2)); 2 s like the paper's motion
  q0: [-1.5707963267948966, 0.0]
  qf: [0.0, -1.5707963267948966]
  duration: 2.0
disturbance:
  # the paper's 100 N m, 10 ms pulse at 2.3 s on both links, scaled by the arms' largest
  # gravity torque (arm horizontal): 100 x 24.525 / 26.487 N m (this arm's G1(0) against
  # the paper arm's)
  amplitude: 92.59
  start: 2.3
  duration: 0.01
  shape: pulse
  joints: [0, 1]
  side: link
t_end: 4.0
