# A 50 kg arm in SDFormat (arm50.sdf) with the paper's scenario sized for it.
name: arm50
arm:
  model: arm50.sdf  # relative to this file
  # N m/rad: as stiff relative to its gravity torques (299 and 59 N m) as the paper's arm
  stiffness: [17000.0, 12000.0]
  # kg m^2, reflected through the gearboxes (assumed: 4 % and 21 % of the links' inertia
  # about their joints stretched out, 25.5 and 2.4 kg m^2; 10 % and 83 % on the paper's arm)
  motor_inertia: [1.0, 0.5]
  tip_frame: tip
disturbance:
  # the paper's 100 N m, 10 ms pulse at 2.3 s, scaled by this arm's largest gravity torque
  # (stretched out horizontally) over the paper arm's, 26.49 N m: 100 x 299.2 / 26.49
  amplitude: 1129.6
  start: 2.3
  duration: 0.01
