"""Reports: the paper's tables from a store (cells, bolding by a t-test, the published numbers
beside), their renderings, the paper's claims, online tables and the order of methods.
"""
