"""Analysis of logged runs: metrics, the empirical L2 gain, the targets, a run's row.

Pure functions of logs (`metrics`, `l2gain`, `targets`), and `evaluate`, which
puts them together for one `SimResult`.
"""
