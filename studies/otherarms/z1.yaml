# A Unitree Z1 with flexible joints: a small 6-joint arm whose file carries a gripper.
#
# The links are example-robot-data's z1.urdf, the chain to link06; the gripper's
# revolute jointGripper (off the chain) is welded closed at 0 and its jaw counts in
# link 6. Drives: the Panda scenario's values times s = this arm's largest gravity
# torque over the joint limits (19.09 N m, joint2) over the Panda's (56.89 N m) =
# 0.3356: joints 1-3 15000 N m/rad and 0.2 kg m^2 times s, the wrist's 5000 and 0.05
# times s (our assumption, not Unitree's data).
name: z1
controller: proposed
engine: fused
arm:
  model: package://example-robot-data/robots/z1_description/urdf/z1.urdf
  tip_frame: link06
  weld: {jointGripper: 0.0}
  stiffness: [5030.0, 5030.0, 5030.0, 1680.0, 1680.0, 1680.0]
  motor_inertia: [0.06711, 0.06711, 0.06711, 0.01678, 0.01678, 0.01678]
  damping: 0.1  # N m s/rad motor side, the Panda scenario's assumption
trajectory:
  # inside joint2's [0, 2.97] and joint3's [-2.88, 0] limits: shoulder up 1 rad, elbow
  # folded back, to a reach
  q0: [0.0, 1.0, -1.0, 0.0, 0.0, 0.0]
  qf: [0.6, 1.6, -1.4, 0.4, 0.4, 0.5]
  duration: 2.0
disturbance:
  amplitude: 100.0
  start: 2.3
  duration: 0.01
  shape: pulse
  joints: [0, 1, 2, 3, 4, 5]
  # each joint's largest gravity torque over the limits (N m: 0, 19.09, 8.19, 2.79,
  # 1.49, 0.01) over the paper arm's 26.48 N m
  weights: [0.0, 0.7209, 0.3093, 0.1054, 0.05627, 0.0003776]
t_end: 4.0
