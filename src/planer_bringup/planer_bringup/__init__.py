"""Whole-machine assembly: scenarios, the graph runner, planer-machine and the demo."""
