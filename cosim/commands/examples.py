"""``cosim examples [DIR] [--force]``: copy the commented example scenarios into DIR, for you to edit.

A thin wrapper over :func:`cosim.examples`.
"""

from __future__ import annotations

import argparse


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", nargs="?", default="cosim_examples", metavar="DIR",
                        help="folder to copy them into (default: cosim_examples)")
    parser.add_argument("--force", action="store_true", help="overwrite files already in DIR")


def run(args: argparse.Namespace) -> int:
    import cosim

    written = cosim.examples(args.dir, overwrite=args.force)
    for p in written:
        print(p)
    print(f"{len(written)} files in {args.dir}; try: cosim run {args.dir}/paper_fig5.toml --set run.stop=2\n"
          f"bring your own plant: start from {args.dir}/thirdparty_plant.toml "
          f"(python {args.dir}/thirdparty/build.py builds the stand-in vendor FMU it names)")
    return 0
