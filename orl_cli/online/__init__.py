"""Observational RL in the loop: an agent that collects its own data, refits its model and
replans, and its exploration strategies.
"""
