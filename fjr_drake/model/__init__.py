"""The model: the arm's parameters and equations (13)-(14) as pure functions, and time jets.

Nothing here imports `pydrake.systems`: these are plain functions of arrays and a
parameters object, generic over float, AutoDiffXd, Expression, jets and batches.
"""
