"""biax: DEM simulation of the biaxial compression test with flexible lateral boundaries."""

__version__ = "0.1.0"
