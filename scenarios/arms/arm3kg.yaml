# The issue's 3 kg / 1.5 kg, 0.4 m arm (arm3kg.urdf) with the Acrobot scenario's motion and
# pulse (scenarios/acrobot_flexible.yaml), not re-scaled to it: 1.75 times its own scaled
# pulse (52.8 N m), which kicks link 2 to 26.5 rad/s.
name: arm3kg
arm:
  model: arm3kg.urdf  # relative to this file
  # N m/rad: about the paper arm's deflection under gravity (14.0 and 2.2 N m of gravity
  # torque stretched out: 1.0 and 0.21 degrees, 1.0 and 0.28 on the paper's arm)
  stiffness: [800.0, 600.0]
  tip_frame: tip
trajectory:
  q0: [-1.5707963267948966, 0.0]
  qf: [0.0, -1.5707963267948966]
  duration: 2.0
disturbance:
  # the Acrobot scenario's pulse as it is (the paper's scaled to the Acrobot), 1.75 times
  # the one scaled to this arm (100 x 14.0 / 26.49 = 52.8 N m)
  amplitude: 92.59
  start: 2.3
  duration: 0.01
