"""Simulated planing machine: spindle plant, feed table, ECAT surface simulator and replay driver."""
