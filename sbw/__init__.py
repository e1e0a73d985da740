"""Shared package of the steer-by-wire prototype.

Pure modules (``signals``) are importable without Zenoh; the Zenoh helpers,
messages, node runtime and the ``sbw`` CLI live in their own modules and are
only imported by the node adapters and the command line.
"""

__version__ = "0.1.0"
