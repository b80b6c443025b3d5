"""Studies built on the package: the paper's experiment, the control-rate study, the
benchmark and the Monte Carlo sweeps.
"""
