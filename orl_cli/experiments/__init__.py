"""Experiments: spec files (offline and online, one shared preamble), their fingerprints,
memory checks, the sweep over tasks (joblib, or dask in ``cluster`` only) and ``orl compare``.
"""
