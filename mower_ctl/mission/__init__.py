"""Orchard missions: a whole block from a GeoJSON map (docs/missions.md).

``geomap`` reads and checks the map, ``lanes`` derives the lanes from adjacent rows,
``dubins`` and ``turns`` make the headland turns, ``plan`` orders the passes. Pure: no
device, no socket; the map is the only file read here.
"""
