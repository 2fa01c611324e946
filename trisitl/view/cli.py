"""``trisitl view``: the live 3-D view of running vehicles, or the replay of a flight log (docs/view.md).

trisitl view [--instance N] [--count N] [--port P]     attach to running vehicles
trisitl view LOG.tlog [--speed F] [--port P]            play a flight log (.ulg or .tlog)
"""

from __future__ import annotations

import argparse
import sys

from trisitl_foundation import lifetime


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", nargs="?", default=None, metavar="LOG", help="a flight log (.ulg or .tlog) to play instead")
    p.add_argument("--instance", type=int, default=0, metavar="N", help="the first vehicle's instance (default 0)")
    p.add_argument("--count", type=int, default=1, metavar="N", help="vehicles from --instance (default 1)")
    p.add_argument(
        "--port",
        type=int,
        default=None,
        metavar="PORT",
        help="HTTP port on 127.0.0.1 (default: the first free from 8470)",
    )
    p.add_argument(
        "--airframe",
        metavar="FILE",
        default=None,
        help="airframe drawn in a replay (default the built-in; live vehicles say their own)",
    )
    p.add_argument("--speed", type=float, default=1.0, metavar="F", help="replay speed (default 1)")
    lifetime.add_exit_with_argument(p, "the viewer")


def replay_fleet(airframe_path: str | None):
    from trisitl_foundation.airframe import load_airframe
    from trisitl_foundation.view_wire import geometry_of
    from trisitl.view.state import Fleet

    return Fleet(geometry_of(load_airframe(airframe_path)))


def serve_replay(events, fleet, port: int | None, speed: float = 1.0) -> int:
    from trisitl.view.replay import Player
    from trisitl.view.server import ViewServer

    if not events:
        print("trisitl view: nothing to play", file=sys.stderr)
        return 1
    player = Player(fleet, events, speed=speed)
    print(f"view: replay of {player.duration:.1f} s", flush=True)
    return ViewServer(fleet, port, player=player).run()


def run(args) -> int:
    from trisitl_foundation.hil import MAX_INSTANCE
    from trisitl.view.server import ViewServer

    lifetime.exit_with(getattr(args, "exit_with", None))
    if args.log is not None:
        from trisitl.view.replay import ReplayError, log_events

        try:
            events = log_events(args.log)
        except OSError as exc:
            print(f"trisitl view: {args.log}: {exc.strerror or exc}", file=sys.stderr)
            return 2
        except ReplayError as exc:
            print(f"trisitl view: {exc}", file=sys.stderr)
            return 2
        return serve_replay(events, replay_fleet(args.airframe), args.port, args.speed)
    if args.count < 1 or args.instance < 0 or args.instance + args.count - 1 > MAX_INSTANCE:
        print(
            f"trisitl view: instances {args.instance}..{args.instance + args.count - 1} are not within "
            f"0..{MAX_INSTANCE}",
            file=sys.stderr,
        )
        return 2
    return ViewServer(None, args.port, instances=tuple(range(args.instance, args.instance + args.count))).run()
