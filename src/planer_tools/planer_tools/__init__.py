"""Monitoring without the ros2 CLI: planer-echo and planer-topics."""
