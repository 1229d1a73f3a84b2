"""kneectl: a control system for actuated (powered) above-knee prostheses.

Layers, with imports pointing one way only (see ``docs/architecture.md``)::

    sensing -> recognition -> trajectory -> regulation -> plant (actuation)

``runtime``, ``evaluation``, ``reports``, ``apps`` and ``cli`` sit above and compose the
layers.
"""

__version__ = "0.1.0"
