"""Compiled code: the tracer (`tape`) and the compiled plant, laws and loop (`functions`).

The C code is not a second model: it is the pure Python functions of `model` and
`laws`, traced operation by operation.
"""
