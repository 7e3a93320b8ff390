"""``python -m cosim.peer SCENARIO [--component ctrl] [--port 0] [--set C.K=V]``: a block served over UDP.

The reference peer of the ``UdpPeer`` block (``cosim.engine.model.udp``: the packet, the order of
calls): it builds component ``--component`` of SCENARIO exactly as a run would (e.g. the adaptive
controller of ``scenarios/paper_fig5.toml``, eqs. (16)-(18)), binds ``--host`` (default 127.0.0.1)
and ``--port`` (0: any free one), prints ``listening on HOST:PORT`` and answers until killed:
the hello (step -1) with the outputs at t_0; step n (t_n, inputs) with ``update(t_n, inputs)``
and then the outputs at t_{n+1} = t_0 + (n + 1) h.  A repeated step is answered again from the
same outputs (its update is not repeated), so a lost reply costs the block a retry, not the law.
"""

from __future__ import annotations

import argparse
import socket
import sys

from cosim.engine.errors import UserError
from cosim.engine.model.blocks import ScalarBlock
from cosim.engine.model.scenario import load_scenario
from cosim.engine.model.system import load_component
from cosim.engine.model.udp import HELLO, pack, unpack


def serve(scenario: str, component: str, host: str = "127.0.0.1", port: int = 0,
          sets: list[str] | None = None) -> None:
    """Serve ``component`` of ``scenario`` on ``host:port`` until killed (module docstring).

    Parameters
    ----------
    scenario : str
        The scenario file that defines the component (its block and parameters, ``[run]`` start and step).
    component : str
        The component to serve: a block (a controller), not an FMU.
    host : str
        The address to bind.
    port : int
        The port (0: a free one, printed).
    sets : list of str, optional
        ``COMP.NAME=VALUE`` changes, as ``cosim run --set`` (e.g. ``ctrl.t_on=0.1``).
    """
    from cosim.commands.run import apply_sets  # noqa: PLC0415 - the one parser of --set

    sc = load_scenario(scenario)
    sc = apply_sets(sc, sets or [])
    comps = sc.data["components"]
    if component not in comps or "block" not in comps[component]:
        raise UserError(f"{scenario}: no block component {component!r} to serve (blocks: "
                        f"{', '.join(n for n, c in comps.items() if 'block' in c)}).")
    block = load_component(sc, component, comps[component], {})
    t0, h = sc.run["start"], sc.run["step"]
    scalar = isinstance(block, ScalarBlock)

    def out(t: float) -> tuple[float, ...]:
        return (block.output_scalar(t),) if scalar else tuple(block.output(t, [0.0] * len(block.inputs)))

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, port))
    print(f"listening on {host}:{sock.getsockname()[1]}", flush=True)
    last_step, last_reply = None, b""
    while True:
        data, peer = sock.recvfrom(65536)
        try:
            step, t, vals = unpack(data)
        except ValueError:
            continue
        if step != last_step:
            if step == HELLO:
                last_reply = pack(HELLO, t, out(t))
            else:
                if scalar:
                    block.update_scalar(t, vals[0])
                else:
                    block.update(t, list(vals))
                t1 = t0 + (step + 1) * h   # the plan's t of step n + 1, computed as it computes it
                last_reply = pack(step, t1, out(t1))
            last_step = step
        sock.sendto(last_reply, peer)


def main(argv: list[str] | None = None) -> int:
    """The command line (module docstring); the exit code (2: bad input).

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``).
    """
    ap = argparse.ArgumentParser(prog="python -m cosim.peer", description=__doc__.splitlines()[0])
    ap.add_argument("scenario", help="the scenario that defines the component")
    ap.add_argument("--component", default="ctrl", help="the block to serve (default ctrl)")
    ap.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    ap.add_argument("--port", type=int, default=0, help="port (default 0: a free one, printed)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="COMP.NAME=VALUE",
                    help="change a parameter of the scenario, as cosim run --set")
    args = ap.parse_args(argv)
    try:
        serve(args.scenario, args.component, args.host, args.port, args.sets)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
