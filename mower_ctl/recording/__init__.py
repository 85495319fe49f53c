"""The black box: MCAP recording of every raw input and decision (recorder.py), reading a
recording back, finished or not (reading.py), deterministic replay through the loop
(replay.py) and the exports for other tools (export.py). docs/recording.md."""
