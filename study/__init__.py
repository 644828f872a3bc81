"""delta-study: a computational validation of the simplified MBS model of the D3S-800 Delta robot.

Data flows one way: robot parameters + trajectory -> pipeline -> per-sample results -> per-chain
metrics -> figures and report. See README.md for the map of modules.
"""

__version__ = "0.1.0"
