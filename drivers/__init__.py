"""Device I/O: each device is a pure codec (bytes <-> messages) plus a thin transport reader.

Drivers import :mod:`mower_ctl.messages` and their own modules only.
"""
