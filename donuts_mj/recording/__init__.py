"""Headless logging of a simulation: rerun recordings, offscreen video and rrd utilities."""
