"""delta-study: a computational validation of the simplified MBS model of the D3S-800 Delta robot.

Data flows one way: robot parameters + trajectory -> pipeline -> per-sample results -> per-chain
metrics -> figures and report. See README.md for the map of modules.

The Python API (``study.api``) is re-exported here and imported on first use, so ``import study`` stays
cheap (no pandas, no engine)::

    from study import load_robot, path, run, compare
"""

__version__ = "0.1.0"

#: Names re-exported from ``study.api`` (PEP 562: imported when first asked for).
_API = ("load_robot", "path", "run", "compare", "validate", "control", "size", "pipeline_names", "pipeline_spec",
        "Validation")

__all__ = [*_API, "__version__"]


def __getattr__(name: str):
    if name in _API:
        from study import api

        return getattr(api, name)
    raise AttributeError(f"module 'study' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])
