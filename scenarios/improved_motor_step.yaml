# The improved law (docs/improved.md) under a constant load on the motor side: 100 N m on
# both motors from t = 2.3 s (tau_m of (14)), nominal plant; `fjr run --scenario` this.
name: motor_step
controller: improved
disturbance:
  amplitude: 100.0
  start: 2.3
  shape: step
  side: motor
