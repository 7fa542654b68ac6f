"""Robot brains that could run on a real robot: codec, reconstruction, estimators, control.

Nothing here imports pymunk or the simulator; robots talk through ``comms``.
"""
