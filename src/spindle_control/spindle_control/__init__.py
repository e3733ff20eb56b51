"""Encoder-synchronised LQG run-out compensation and vibration cancellation controller."""
