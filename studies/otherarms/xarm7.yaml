# A UFACTORY xArm7 with flexible joints: the paper's experiment on a second 7-joint arm.
#
# The links are example-robot-data's xarm7.urdf, the chain to its flange link_eef (the
# file fixes the base to the world). The file's joint friction and its transmissions'
# mechanicalReduction (100) are read past by Drake; the drives are given here instead.
# Drives: the Panda scenario's values times s = this arm's largest gravity torque over
# the joint limits (32.8 N m, joint2) over the Panda's (56.89 N m) = 0.5766: joints 1-4
# 15000 N m/rad and 0.2 kg m^2 times s, the wrist's 5000 and 0.05 times s (our
# assumption, not UFACTORY's data).
name: xarm7
controller: proposed
engine: fused
arm:
  model: package://example-robot-data/robots/xarm_description/urdf/xarm7.urdf
  tip_frame: link_eef
  stiffness: [8650.0, 8650.0, 8650.0, 8650.0, 2880.0, 2880.0, 2880.0]
  motor_inertia: [0.1153, 0.1153, 0.1153, 0.1153, 0.02883, 0.02883, 0.02883]
  damping: 0.1  # N m s/rad motor side, the Panda scenario's assumption
trajectory:
  # from a bent pose (elbow 0.8 rad, wrist 1.2 rad) to a reach, inside joint4's
  # [-0.19, 3.93] and joint6's [-1.69, 3.14] limits
  q0: [0.0, -0.4, 0.0, 0.8, 0.0, 1.2, 0.0]
  qf: [0.5, 0.1, 0.3, 1.4, 0.3, 1.6, 0.6]
  duration: 2.0
disturbance:
  amplitude: 100.0
  start: 2.3
  duration: 0.01
  shape: pulse
  joints: [0, 1, 2, 3, 4, 5, 6]
  # each joint's largest gravity torque over the limits (N m: 0, 32.8, 15.57, 12.65,
  # 1.12, 1.13, 0.01) over the paper arm's 26.48 N m
  weights: [0.0, 1.239, 0.588, 0.4777, 0.0423, 0.04267, 0.0003776]
t_end: 4.0
