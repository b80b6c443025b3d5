# The paper scenario (docs/paper.md), proposed controller, nominal plant.
name: nominal
controller: proposed
plant:
  mass: 1.0
  stiffness: 1.0
  motor_inertia: 1.0
  damping: 1.0
backstepping:
  variant: combined
  lam: [40.0, 40.0]
  alpha1: 150.0
  alpha2: 150.0
  c11: 0.0
  d1: 0.0
  d2: 1.0
  eps1: 1.0e-06
  c22: 0.0
  k1: 3000.0
  k2: 0.0
  k3: 0.0
  eps2: 0.1
  j_max_factor: 1.0
  norm_smoothing: 1.0e-06
  storage_weight: 0.0
baseline:
  omega: 52.5
  integral: true
design: ''
trajectory:
  q0: [0.0, 0.0]
  qf: [3.141592653589793, 1.5707963267948966]
  duration: 2.0
  t0: 0.0
disturbance:
  amplitude: 100.0
  start: 2.3
  duration: 0.01
  shape: pulse
  joints: [0, 1]
  side: link
simulator:
  integration_scheme: runge_kutta3
  max_step_size: 0.001
  accuracy: 1.0e-07
  use_error_control: true
  start_time: 0.0
  target_realtime_rate: 0.0
  publish_every_time_step: false
t_end: 4.0
log_period: 0.001
seed: 0
divergence_bound: 1000.0
max_wall_s: 300.0
