"""The base every layer imports: the strict config base and YAML loading, the error
types, progress bars, unit constants, UR names, ROS 2 MCAP/CDR writing, file names.

It imports no other project package.
"""
