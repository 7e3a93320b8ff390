"""Co-simulation master: components, system, master loop, recorder, scenarios, reports."""
