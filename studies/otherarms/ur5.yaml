# A Universal Robots UR5 with flexible joints: the paper's experiment on a 6-joint arm
# nobody tuned it for, written as a user would (scenarios/panda_flexible.yaml's recipe).
#
# The links are example-robot-data's ur5_robot.urdf, the chain from the base to the tool
# flange (tool0); the file fixes its base to the world, so nothing is welded.
# Drives: the Panda scenario's values scaled by this arm's size, s = its largest gravity
# torque over the joint limits (59.32 N m, shoulder_lift) over the Panda's (56.89 N m):
# s = 1.043. The three large drives (base, shoulder, elbow) get the Panda's 15000 N m/rad
# and 0.2 kg m^2 times s, the three wrist drives its 5000 N m/rad and 0.05 kg m^2 times s
# (so every motor mode sqrt(k/J) is the Panda's); our assumption, not UR's data.
name: ur5
controller: proposed
engine: fused
arm:
  model: package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf
  tip_frame: tool0
  stiffness: [15640.0, 15640.0, 15640.0, 5214.0, 5214.0, 5214.0]
  motor_inertia: [0.2085, 0.2085, 0.2085, 0.05214, 0.05214, 0.05214]
  damping: 0.1  # N m s/rad motor side, the Panda scenario's assumption
trajectory:
  # from UR's upright "home" (upper arm vertical, forearm horizontal) to a reach 2 s later
  q0: [0.0, -1.571, 1.571, -1.571, -1.571, 0.0]
  qf: [0.6, -1.1, 1.2, -1.6, -1.2, 0.5]
  duration: 2.0
disturbance:
  amplitude: 100.0
  start: 2.3
  duration: 0.01
  shape: pulse
  joints: [0, 1, 2, 3, 4, 5]
  # each joint's largest gravity torque over the limits (N m: 0, 59.32, 15.86, 0.17, 0,
  # 0; joints 1 and 5-6 carry none at some pose sampled) over the paper arm's 26.48 N m
  weights: [0.0, 2.240, 0.599, 0.0064, 0.0, 0.0]
t_end: 4.0
