"""The black box: MCAP recording of every raw input and decision (recorder.py), reading a
recording back, finished or not (reading.py), and deterministic replay through the loop
(replay.py). docs/recording.md."""
