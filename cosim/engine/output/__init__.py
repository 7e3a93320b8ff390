"""Output.

The recorder (crash-safe signals), the run folder (run.json, locks, recovery), results, progress.
"""
