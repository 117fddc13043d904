"""A minimal Zenoh router: ``python -m cspr.bus.router --listen tcp/127.0.0.1:7447``.

A zenoh session in router mode, for the machines where zenohd is not installed (the soak, the tests, a bare-metal
control PC whose router is a systemd unit of this project). Client sessions (``cspr core --mode client``) and peers
(the job service, the 3D view) connect to it; it routes their samples, queries and liveliness tokens. Scouting is
off: every endpoint is explicit. It runs until SIGTERM or SIGINT.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import threading

import zenoh

from cspr.bus.zenoh_config import check_endpoint

log = logging.getLogger("cspr.bus.router")


def router_config(listen: list[str]) -> zenoh.Config:
    """A router's zenoh.Config listening on the given endpoints, scouting off."""
    for ep in listen:
        check_endpoint(ep, "listen endpoint")
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps("router"))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps(listen))
    return cfg


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cspr.bus.router", description=__doc__.splitlines()[0])
    ap.add_argument(
        "--listen",
        action="append",
        default=None,
        help="endpoint to listen on (repeatable; default tcp/127.0.0.1:7447, loopback only)",
    )
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    listen = args.listen or ["tcp/127.0.0.1:7447"]
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    session = zenoh.open(router_config(listen))
    log.info("cspr zenoh router listening on %s", ", ".join(listen))
    try:
        stop.wait()
    finally:
        session.close()
    log.info("cspr zenoh router stopped")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
