"""Running scenarios: the diagram factory, the engines, `simulate` and its results.

`diagram` (the modular closed loop and the design a scenario uses), `batched`
(N arms in the fused loop), `simulate` (the one entry point) and `results`
(`SimResult`, `BatchResult`, the divergence monitor, failure texts).
"""
