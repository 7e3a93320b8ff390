"""Stepping.

The step plan (the master algorithm), its compiled executor and native loop (``c/``), block checks.
"""
