"""mower-ctl: the controller of an orchard mowing robot."""

__version__ = "0.1.0"
