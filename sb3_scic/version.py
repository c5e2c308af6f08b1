"""The single source of the package version (read by setup.cfg and ``sb3_scic.__version__``)."""

__version__ = "0.1.0"
