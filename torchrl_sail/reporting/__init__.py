"""Reporting: tables and figures of finished runs.

- :mod:`torchrl_sail.reporting.aggregate` tabulates a folder of runs (a Hydra multirun):
  ``python -m torchrl_sail.reporting.aggregate multirun/DIR`` (or ``sail-aggregate multirun/DIR``).
- :mod:`torchrl_sail.reporting.figures` draws the figure each racetrack and walker run writes.
"""
