"""Scenario definitions and pattern data that ship with the simulator.

This is a data package: ``importlib.resources.files("scenarios")`` finds its
files whether the project runs from a checkout or from an installed wheel.
"""
