"""Helpers every room may use, knowing nothing of the paper: limits of a request (seeds,
memory, workers), atomic files, orl's Parquet files, Arrow columns, printable text, package
resources, BLAS threads and recorded warnings.
"""
