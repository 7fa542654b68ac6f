"""The simulator: world, robot plants, sensors, scenario runner, metrics, plots and CLI."""

__version__ = "0.1.0"
