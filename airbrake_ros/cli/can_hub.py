"""``python -m airbrake_ros.cli.can_hub``: the loopback CAN bus of the bench, one process.

Serves :class:`~airbrake_ros.can.socketcand_hub.SocketcandHub` on 127.0.0.1 (and, with
``--slcan-link``, slcan adapters on pseudo-terminals) until SIGINT or SIGTERM; writes the
bound port to ``--port-file`` once it listens, which is how
:class:`~airbrake_ros.runner.valve_side.ValveSide` and the tests know it is up. Exit code
2 and one line on stderr when it cannot bind.
"""

from __future__ import annotations

import argparse
import signal
import sys

from airbrake_ros.can.bus import SOCKETCAND_DEFAULT_PORT
from airbrake_ros.can.socketcand_hub import SocketcandHub
from airbrake_ros.system.atomic_file import write_text_atomically
from airbrake_ros.system.realtime import set_realtime_priority


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m airbrake_ros.cli.can_hub",
                                     description="a loopback CAN bus (socketcand protocol)")
    parser.add_argument("--host", default="127.0.0.1", help="loopback address to bind")
    parser.add_argument("--port", type=int, default=SOCKETCAND_DEFAULT_PORT,
                        help="TCP port (0: any free port, see --port-file)")
    parser.add_argument("--port-file", default="", help="write the bound port to this file")
    parser.add_argument("--slcan-link", action="append", default=[], metavar="PATH",
                        help="also serve an slcan (Lawicel) USB-CAN adapter on a new "
                             "pseudo-terminal, symbolically linked at PATH (a client opens "
                             "PATH as its serial device: python-can interface slcan)")
    parser.add_argument("--rt-priority", type=int, default=0,
                        help="SCHED_FIFO priority (needs root; 0: normal scheduling): the "
                             "bus's timing should not depend on the bench computer's load")
    return parser


def _serve(args) -> int:
    hub = SocketcandHub(args.host, args.port)
    for link in args.slcan_link:
        port = hub.add_slcan_port(link)
        print(f"can hub: slcan adapter on {port.path} (link {link})", flush=True)
    why = set_realtime_priority(args.rt_priority)
    if why:
        print(f"can hub: {why}", flush=True)
    if args.port_file:
        # whole or not at all: the starter polls for the file to appear
        write_text_atomically(args.port_file, f"{hub.port}\n", fsync=False)
    print(f"can hub: socketcand protocol on {hub.host}:{hub.port}", flush=True)

    def stop(_signum, _frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
    try:
        hub.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        print(f"can hub: stopped; {dict(hub.stats)}", flush=True)
        hub.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return _serve(args)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
