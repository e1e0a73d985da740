"""Recordings: every message of a vehicle's keys in MCAP (Foxglove, PlotJuggler), crash-safe, and a live bridge.

Pure parts (no Zenoh): the Foxglove schemas and the car's frames
(``foxglove_schemas``, ``car_frames``), the mapping of Zenoh samples to MCAP
channels (``channels``), the writer thread (``pump``), the MCAP file sink and a
reader that survives a missing footer (``mcap_file``), the run's provenance
(``provenance``). Adapters: the recorder (``recorder``, a Zenoh participant) and
the Foxglove WebSocket bridge (``bridge``, with the optional ``foxglove-sdk``).
It stands on ``foundation`` and the console's pure car model; the application
``sbw`` stands on it.
"""
