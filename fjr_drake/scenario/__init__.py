"""The configuration of runs: scenarios, their signals, the realism spec, uncertainty.

Plain typed dataclasses loaded from YAML with Drake's `yaml_load_typed`; nothing
here builds a Drake system.
"""
