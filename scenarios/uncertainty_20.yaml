# Uncertainty model of a Monte Carlo sweep (fjr sweep --uncertainty FILE).
# Each entry is the distribution of a multiplicative factor on the nominal plant
# (docs/paper.md, "Parameters"); the controllers keep the nominal model.
#   !Uniform {min, max}       uniform in [min, max), min > 0
#   !Gaussian {mean, stddev}  normal, redrawn while below min_factor
#   a plain number            fixed
# This file: the paper's +-20 % on masses and stiffnesses, with motor inertias
# and damping uncertain too.
mass: !Uniform {min: 0.8, max: 1.2}            # m1, m2 and I1, I2
stiffness: !Uniform {min: 0.8, max: 1.2}       # k1, k2
motor_inertia: !Gaussian {mean: 1.0, stddev: 0.05}  # J1, J2
damping: !Uniform {min: 0.5, max: 1.5}         # b1, b2
min_factor: 0.05
