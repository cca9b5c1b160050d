"""jadsumo: jam-absorption driving with data assimilation, co-simulated with Eclipse SUMO."""

__version__ = "0.1.0"
