"""Converters from public real data (../shared/data) to the ROS 2 logs the project replays: test tooling only."""
