"""Device I/O: each device is a pure codec (bytes <-> messages) plus a thin transport reader.

Drivers import the ground floor (:mod:`mower_base`) and their own modules only.
"""
