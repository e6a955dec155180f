"""Figures 1-3 of the paper, world, policy, store and online figures. The only room that
imports matplotlib.
"""
