"""The system model.

Scenarios, the system graph, blocks, study plugins, events (the manipulator), did-you-mean.
"""
