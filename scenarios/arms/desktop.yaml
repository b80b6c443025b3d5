# A 0.5 kg desktop arm (desktop.urdf) with the paper's scenario sized for it.
name: desktop
arm:
  model: desktop.urdf  # relative to this file
  # N m/rad: the springs deflect as much under gravity as the paper arm's (0.63 and 0.12
  # N m of gravity torque against 26.5 and 5.9 there)
  stiffness: [36.0, 24.0]
  tip_frame: tip
disturbance:
  # the paper's 100 N m, 10 ms pulse at 2.3 s, scaled by this arm's largest gravity torque
  # (stretched out horizontally) over the paper arm's, 26.49 N m: 100 x 0.6327 / 26.49
  amplitude: 2.389
  start: 2.3
  duration: 0.01
