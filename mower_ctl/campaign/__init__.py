"""Closed-loop campaigns (docs/campaigns.md): many generated orchard blocks, each driven
through the full lockstep simulation, and one report over them.

- ``orchards``: an orchard from a campaign's seed and its index (the block, its obstacles,
  people, canopy and fault), independent of how many orchards the campaign has;
- ``run``: one orchard through ``mission_sim.BlockRun``, to a JSON-able result (a run that
  raises is a failed result with its error);
- ``engine``: the runs on a local process pool or a Dask cluster, sorted by index;
- ``report``: the aggregate (success rate, collisions, row crossings, fence violations,
  coverage, stops by reason, worst cases with the command that reproduces each);
- ``command``: ``mower-ctl campaign``.
"""
