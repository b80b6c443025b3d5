# Baseline PID + feedforward on the plant with the link masses +20 %.
name: mass_p20
controller: baseline
plant:
  mass: 1.2
