"""The control laws as pure functions and their constants (no pydrake.systems).

`backstepping`: the paper's recursive H-infinity laws; `baseline`: PID plus
flexible-joint feedforward; `reference`: the reference vector they read.
"""
