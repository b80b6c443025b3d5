"""The Drake systems: thin LeafSystem wrappers over the pure model and laws.

`plant` (the arm), `controllers` (the laws), `fused` (plant and controller as one
compiled system, N arms at once), `realism` (sample and hold, encoder, noise) and
`multibody` (the links as a MultibodyPlant, for cross-checks and drawing).
"""
