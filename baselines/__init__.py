"""Reference policies for the five-link biped: the report's PD walking controller and the
clustered-regression controller taught from PD gait data. Both offer SB3's ``predict``."""

_LAZY = {
    "PDController": "pd",
    "teach": "cr",
    "ClusteredRegressionController": "cr",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
