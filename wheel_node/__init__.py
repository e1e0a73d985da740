"""Wheel section: SBW plant dynamics, actuator and sensor models (cores), watchdog and node adapter."""
