# The improved law designed for 1 kHz whatever the scenario's control period (its
# improved.period overrides realism.control_period in the period rule): used to measure
# the margin of the 1 kHz design at slower rates, e.g.
#   fjr rates --controllers improved --rates 500,435,400 --scenario scenarios/improved_1khz_design.yaml
controller: improved
improved:
  period: 0.001
