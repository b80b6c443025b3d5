"""Monte Carlo robustness sweeps through Drake: sampling, Dask execution, SQLite store.

A sweep runs one controller on N plants drawn from an `Uncertainty` model; the
controllers keep the nominal model, only the true plant is sampled. `config`
(what defines the samples), `worker` (the unit of work), `store` (the SQLite
file), `driver` (this process or Dask), `replay` (one sample again), `curve`
(success against the uncertainty level) and `report` (summaries and plots).
"""
