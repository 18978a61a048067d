"""NVRadarNet as a library: radar peaks in, obstacles and free space out.

Data flow (one package per stage):
    sources -> preprocess -> labels -> model -> metrics
Nothing in ``core`` imports ``viser`` or ``radarviz``.
"""

__version__ = "0.1.0"
