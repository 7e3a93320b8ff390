"""The file names of a run folder, in one place.

``cosim.engine.output.runfolder`` owns the folder (it writes run.json, the lock and the crash log, and
recovers a dead run); ``cosim.engine.output.recorder`` writes the signals files.  Both take the names from
here, so neither needs the other to know them.
"""

RUN_JSON = "run.json"
SIGNALS = "signals.parquet"
#: the recorder's working files (``output.recorder`` derives them from SIGNALS with these suffixes)
STREAM_SUFFIX = ".arrows"
TAIL_SUFFIX = ".tail"
#: the string table of String columns (one JSON string a line, code k = line k), while a run is going
STRINGS_SUFFIX = ".strings"
STREAM = "signals" + STREAM_SUFFIX
TAIL = "signals" + TAIL_SUFFIX
STRINGS = "signals" + STRINGS_SUFFIX
