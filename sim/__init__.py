"""Offline closed loop: the same cores as the nodes, joined by a virtual network. Never imports Zenoh or viser."""
