"""Worlds: the grid worlds of the paper and terrain worlds, their true model in the 9-outcome
"mapping" parameterization, observations, observed regions and episodes under the true
dynamics.
"""
