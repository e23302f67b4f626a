"""l2s: learning where to sample for analytic motion planning."""
__version__ = "0.1.0"
