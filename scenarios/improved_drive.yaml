# The improved law on a 1 kHz drive with encoders only: the discrete-time controller
# (laws/discrete.py), speeds from the encoder's difference, one sample of delay, the
# drive's torque limit. `fjr run --scenario scenarios/improved_drive.yaml --out out/drive`;
# `fjr export --scenario scenarios/improved_drive.yaml --out out/drive_c --check` writes it
# as C for the drive (docs/deploy.md).
name: drive_1khz
controller: improved
seed: 0
realism:
  control_period: 1.0e-3        # s
  speed: difference
  speed_filter: 500.0           # 1/s: RealismSpec.realistic_drive's at 1 kHz
  delay_samples: 1
  torque_limit: [150.0, 150.0]  # N m
  encoder_resolution: 4.79e-5   # rad per count: 2 pi / 2^17
  angle_noise_std: 1.0e-5       # rad
