"""The generic FMI co-simulation engine: FMUs, blocks, the system graph, the step plan,
recording, scenarios, runs.  It knows nothing of the study built on it (``cosim.study``);
studies add block kinds and scenario tables through ``cosim.engine.model.plugins``.
"""
