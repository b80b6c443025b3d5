# The desktop arm with springs ten times stiffer: motors at 600 and 490 rad/s, faster than
# the improved law's 1 kHz motor loops (300 1/s), so its period rule designs it for 0.5 ms.
name: stiff_desktop
arm:
  model: desktop.urdf  # relative to this file
  stiffness: [360.0, 240.0]
  tip_frame: tip
disturbance:
  # the paper's 100 N m, 10 ms pulse at 2.3 s, scaled by this arm's largest gravity torque
  # (stretched out horizontally) over the paper arm's, 26.49 N m: 100 x 0.6327 / 26.49
  amplitude: 2.389
  start: 2.3
  duration: 0.01
