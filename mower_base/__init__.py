"""The ground floor: what every other package of mower-ctl speaks.

- :mod:`mower_base.messages`: the frozen messages (units in every field name) that drivers,
  the simulator and the controller exchange;
- :mod:`mower_base.params`: the parameter mechanism (``param()``: type, unit in the name,
  range, default and one line of doc, declared once beside its owner) and the strict YAML
  loader;
- :mod:`mower_base.scenario`: the scenario file (lane, start, goal, obstacles, placement on
  the Earth), read by the world and by the controller;
- :mod:`mower_base.clock`: monotonic, simulated and dilated time;
- :mod:`mower_base.cmdline`: exit codes and argument checks shared by both commands;
- :mod:`mower_base.rtproc`: real-time process settings (standard library only).

It imports nothing of ``drivers``, ``sim_hw`` or ``mower_ctl`` (import-linter's layers
contract in pyproject.toml), and no I/O library.
"""
