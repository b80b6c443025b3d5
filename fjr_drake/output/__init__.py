"""Output: tables, figures, the Meshcat animation and JSON helpers (they read saved
results and never simulate).
"""
