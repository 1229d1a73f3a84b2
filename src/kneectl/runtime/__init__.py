"""Runtime: the control loop, safety supervisor, logging and replay (sits above the layers).

Not implemented yet.
"""
