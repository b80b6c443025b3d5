# The paper's scenario exactly as `fjr paper` runs its nominal case of the paper's law
# (tests/scenario/test_scenario.py checks that it is, key by key): the paper's arm
# (no `arm:`), the nominal plant, the 2 s motion to q = (pi, pi/2), the 100 N m pulse
# on both links for 10 ms at 2.3 s, a 4 s run logged every 1 ms.
#   fjr run --scenario scenarios/nominal.yaml --out out/nominal
# repeats `fjr paper`'s `proposed_nominal` row; `--controller baseline|improved|...`
# runs another controller on it. Every key below is a default; a file may give only
# the keys it changes. Units: rad, s, N m; the constants' rules are in docs/tuning.md.
name: nominal
controller: proposed      # proposed | paper_robust | ce | baseline | improved
plant:                    # the true plant: factors on the nominal arm (1: nominal)
  mass: 1.0               # m1, m2, I1, I2
  stiffness: 1.0          # k1, k2
  motor_inertia: 1.0      # J1, J2
  damping: 1.0            # b1, b2
backstepping:             # the paper's law (fjr_drake/laws/backstepping.py)
  lam: [40.0, 40.0]       # Lambda, 1/s
  alpha1: 150.0           # 1/s
  alpha2: 150.0           # 1/s
  c11: 0.0                # the robust terms of III.C: rho1 = c11 |e1| + d1 |s| + d2
  d1: 0.0
  d2: 1.0
  eps1: 1.0e-06
  c22: 0.0                # rho2 = c22 |e2| + k1 |theta - q| + k2 |dq|^2 + k3
  k1: 3000.0
  k2: 0.0
  k3: 0.0
  eps2: 0.1
  j_max_factor: 1.0
  norm_smoothing: 1.0e-06
  storage_weight: 0.0
baseline:                 # PID + flexible-joint feedforward (fjr_drake/laws/baseline.py)
  omega: 52.5             # rad/s, the PID's bandwidth
  integral: true
improved:                 # the improved law's period rule (docs/improved.md)
  period: 0.0             # s; 0: a continuous controller, designed for 1 kHz
  alpha_ratio: 0.4
  filter_ratio: 1.0
  release_ratio: 1.0
  s_loop_ratio: 0.3333333333333333
  rho: 4.0
  lam_max: 20.0
  operating_q2: 1.5707963267948966
  onset_ratio: 1.0
  switch_width: 1.0
  storage_weight: 0.0
  lmi_rule: compress
design:
  file: ''                # an `fjr lmi` design JSON; '': the design stored in the package
trajectory:               # quintic from q0 to qf
  q0: [0.0, 0.0]
  qf: [3.141592653589793, 1.5707963267948966]
  duration: 2.0
  t0: 0.0
disturbance:
  amplitude: 100.0        # N m
  start: 2.3
  duration: 0.01
  shape: pulse            # pulse | step | sine | none
  joints: [0, 1]
  side: link              # link | motor | both
  frequency: 0.0
  weights: []
  phases: []
realism:                  # sampled controller, torque limits, encoder, noise: all off
  control_period: 0.0
  torque_limit: []
  encoder_resolution: 0.0
  angle_noise_std: 0.0
  speed_noise_std: 0.0
simulator:                # Drake's SimulatorConfig (why these values: fjr_drake/scenario/scenario.py)
  integration_scheme: runge_kutta3
  max_step_size: 0.01
  accuracy: 0.0001
  use_error_control: true
  start_time: 0.0
  target_realtime_rate: 0.0
  publish_every_time_step: false
t_end: 4.0
log_period: 0.001
seed: 0
engine: auto              # auto | compiled | python | fused
divergence_bound: 1000.0  # rad, rad/s: a run beyond it stops as failed
max_wall_s: 300.0         # s of wall-clock time before a run stops as failed
