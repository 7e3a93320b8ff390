"""The shipped scenario files, as package data: the paper's scenarios (``paper_fig*.toml``, ...),
the sweeps, the scripting example (``fig5_script.py``) and the vendor-plant example (``thirdparty/``).

Found with ``importlib.resources.files("scenarios")`` (``cosim.study.paper.shipped_dir``), so
``cosim paper`` and ``cosim examples`` work from an installed wheel as from a checkout.
"""
