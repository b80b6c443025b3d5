# The README's five lines: Drake's Acrobot as a flexible-joint arm, with the paper's
# scenario as it is (its motion to (pi, pi/2) and its 100 N m pulse).
name: readme_acrobot
arm:
  model: package://drake/examples/acrobot/Acrobot.urdf
  stiffness: [1400.0, 2000.0]
  motor_inertia: [0.3, 0.1]
  tip_frame: hand
