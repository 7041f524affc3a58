"""Converters from public real data (../shared/data) to the logs the project replays, and slices of its logs: test
tooling only."""
