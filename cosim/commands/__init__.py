"""Sub-commands of the ``cosim`` CLI (see ``cosim.cli``)."""

import time as _time

#: when the CLI started its commands (`cosim run`'s summary line gives the whole command's time)
STARTED = _time.perf_counter()
