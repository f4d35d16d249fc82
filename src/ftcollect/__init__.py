"""ftcollect: force sensing without a force/torque sensor, from collection to trained estimator."""

__version__ = "0.1.0"

__all__ = ["__version__"]
