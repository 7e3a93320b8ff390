"""Sub-commands of the ``cosim`` CLI (see ``cosim.cli``)."""
