"""Our FMUs: plant definitions (``fmus.plants``), the LTI-to-FMU generator and the build."""
