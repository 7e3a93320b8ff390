"""Processes.

The supervised child every run and validation executes in (isolate) and its other side (child).
"""
