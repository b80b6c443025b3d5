# A Universal Robots UR10 with flexible joints: the UR5 scenario (ur5.yaml) on the
# larger arm of the same kinematic family, as a size check.
#
# The links are example-robot-data's ur10_robot.urdf, the chain to the flange tool0.
# Drives: the Panda scenario's values times s = this arm's largest gravity torque over
# the joint limits (121.0 N m, shoulder_lift) over the Panda's (56.89 N m) = 2.127: the
# large drives 15000 N m/rad and 0.2 kg m^2 times s, the wrist's 5000 and 0.05 times s
# (our assumption, not UR's data).
name: ur10
controller: proposed
engine: fused
arm:
  model: package://example-robot-data/robots/ur_description/urdf/ur10_robot.urdf
  tip_frame: tool0
  stiffness: [31900.0, 31900.0, 31900.0, 10630.0, 10630.0, 10630.0]
  motor_inertia: [0.4254, 0.4254, 0.4254, 0.1063, 0.1063, 0.1063]
  damping: 0.1  # N m s/rad motor side, the Panda scenario's assumption
trajectory:
  # the UR5 scenario's poses: from the upright home to a reach
  q0: [0.0, -1.571, 1.571, -1.571, -1.571, 0.0]
  qf: [0.6, -1.1, 1.2, -1.6, -1.2, 0.5]
  duration: 2.0
disturbance:
  amplitude: 100.0
  start: 2.3
  duration: 0.01
  shape: pulse
  joints: [0, 1, 2, 3, 4, 5]
  # each joint's largest gravity torque over the limits (N m: 0, 121.0, 34.23, 0.23, 0,
  # 0) over the paper arm's 26.48 N m
  weights: [0.0, 4.569, 1.293, 0.008686, 0.0, 0.0]
t_end: 4.0
