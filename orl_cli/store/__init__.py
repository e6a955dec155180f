"""The result store: task files, the manifest, growth by methods, locking between processes,
its summary, and the rows of online runs.
"""
