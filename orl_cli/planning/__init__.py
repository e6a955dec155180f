"""Planning on a model: value and policy iteration and exact policy evaluation (``solve``),
the metrics of the paper's tables (KL, policy value), planned policies, dense exports for
other MDP libraries, and reward models.
"""
