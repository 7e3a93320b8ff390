"""The jitter-suppression study on top of the engine: the paper's controllers as blocks,
identification of a nominal model G0, the paper reproduction, metrics and reports, sweeps.

It registers itself with the engine through the entry point ``cosim.plugins``
(``cosim.study.plugin.register``).
"""
