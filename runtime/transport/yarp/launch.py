"""What ``graspaff serve`` calls for YARP: its options, and one call that starts the ports.

Kept here so that ``cmd_serve.py`` only adds :func:`add_options` and calls :func:`start`
(and ``stop()`` on what it returns).
"""

from __future__ import annotations

import argparse
import logging

__all__ = ["add_options", "start"]


def add_options(p: argparse.ArgumentParser) -> None:
    """The ``--yarp`` options of ``graspaff serve``."""
    y = p.add_argument_group("YARP (the iCub middleware; docs/yarp.md)")
    y.add_argument("--yarp", metavar="NAME",
                   help="open YARP ports NAME/rpc (questions as Bottles, tcp and text carriers), "
                        "NAME/announce:i and NAME/tables:o, registered with the YARP name server "
                        "(e.g. /graspaff; default: none)")
    y.add_argument("--yarp-server", metavar="HOST:PORT",
                   help="the YARP name server (default: as YARP finds it, from yarp.conf in "
                        "$YARP_CONFIG_HOME, $XDG_CONFIG_HOME/yarp or ~/.config/yarp)")


def _config(args):
    from graspaff.runtime.transport.server import ServerConfig   # lazy (start-up): only with --yarp
    return ServerConfig(max_connections=args.max_connections, max_per_peer=args.max_per_peer,
                        connect_rate=args.connect_rate or None,
                        frame_timeout=args.frame_timeout)


def start(args: argparse.Namespace, holder, log: logging.Logger):
    """Start the YARP ports of ``serve --yarp NAME`` (None without ``--yarp``); prints where
    they are. Bad options, no name server, or a name in use: one :class:`InputError`."""
    if not getattr(args, "yarp", None):
        if getattr(args, "yarp_server", None):
            from graspaff.errors import InputError   # lazy (start-up): only with --yarp
            raise InputError("--yarp-server needs --yarp NAME")
        return None
    from graspaff.errors import InputError   # lazy (start-up): only with --yarp
    from graspaff.runtime.transport.announce import describe_announce   # lazy (start-up): only with --yarp
    from graspaff.runtime.transport.yarp.nameserver import NameServerError   # lazy (start-up): only with --yarp
    from graspaff.runtime.transport.yarp.service import YarpService   # lazy (start-up): only with --yarp

    def announced(ann):
        try:
            log.info("YARP announce: %s", describe_announce(ann, service.responder.layout))
        except (IndexError, ValueError):
            log.info("YARP announce: %r", ann)

    try:
        service = YarpService(args.yarp, holder, server=args.yarp_server, config=_config(args),
                              logger=logging.getLogger("graspaff.yarp"), on_announce=announced)
        service.start()
    except ValueError as exc:
        raise InputError(str(exc)) from None
    except NameServerError as exc:
        raise InputError(str(exc)) from None
    except OSError as exc:
        raise InputError(f"--yarp {args.yarp}: cannot open its ports ({exc.strerror or exc})") from None
    where = ", ".join(f"{name} {h}:{p}" for name, (h, p) in service.addresses().items())
    print(f"yarp: {where} (name server {service.ns.host}:{service.ns.port}, {service.where})",
          flush=True)
    return service
