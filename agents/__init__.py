"""A robot: HOCBF constraints, nominal controller, per-robot QP and the process loop.

The math modules (`hocbf`, `nominal`, `qp`, `estimators`, `controller`) are pure: numpy
arrays in, arrays out, no I/O. `process` is the only module that talks to Zenoh.
"""
