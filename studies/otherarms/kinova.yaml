# A Kinova Jaco 2 (j2s6s200, 6 joints, spherical wrist) with flexible joints.
#
# The links are example-robot-data's kinova.urdf, the chain to the end-effector frame;
# the file leaves its base free (Drake would float it), so it is welded to the world
# where the file puts it, and its fingers are fixed joints already. Joints 1, 4 and 6
# are continuous; joints 2, 3 and 5 have limits that run past pi (joint 2: 0.82 to
# 5.46 rad), and the motion below crosses pi on joint 2.
# Drives: the Panda scenario's values times s = this arm's largest gravity torque over
# the joint limits (20.73 N m, joint 2) over the Panda's (56.89 N m) = 0.3644: joints 1-3
# 15000 N m/rad and 0.2 kg m^2 times s, the wrist's 5000 and 0.05 times s (our
# assumption, not Kinova's data).
name: kinova
controller: proposed
engine: fused
arm:
  model: package://example-robot-data/robots/kinova_description/robots/kinova.urdf
  tip_frame: j2s6s200_end_effector
  stiffness: [5470.0, 5470.0, 5470.0, 1820.0, 1820.0, 1820.0]
  motor_inertia: [0.07288, 0.07288, 0.07288, 0.01822, 0.01822, 0.01822]
  damping: 0.1  # N m s/rad motor side, the Panda scenario's assumption
trajectory:
  # from near Kinova's home (joint 2 at 2.9 rad) over pi to a reach
  q0: [0.0, 2.9, 1.3, 0.0, 2.0, 0.0]
  qf: [0.6, 3.6, 1.8, 0.4, 2.4, 0.5]
  duration: 2.0
disturbance:
  amplitude: 100.0
  start: 2.3
  duration: 0.01
  shape: pulse
  joints: [0, 1, 2, 3, 4, 5]
  # each joint's largest gravity torque over the limits (N m: 0, 20.73, 8.19, 1.91,
  # 1.91, 0) over the paper arm's 26.48 N m
  weights: [0.0, 0.7829, 0.3093, 0.07213, 0.07213, 0.0]
t_end: 4.0
