"""Talking to machines: the UR controller (send, session) and GRBL pen plotters over serial."""
