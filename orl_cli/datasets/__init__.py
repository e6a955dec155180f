"""Transition data: datasets with their world, observations and regions (sampled, collected
by a policy, or the user's own), model files, and a dataset's true model.
"""
