"""Co-simulation of FMUs with adaptive jitter suppression: the engine (``cosim.engine``) and the study
built on it (``cosim.study``)."""

from cosim import _moved

_moved.install()
