"""Demonstrations and calibration experiments (not part of the installed package)."""
