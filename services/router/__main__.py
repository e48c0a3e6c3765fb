"""`hexapod router`: run a Zenoh session in router mode until SIGINT/SIGTERM.

Subscribes and publishes nothing itself: it routes pub/sub, queries and liveliness between the
services that connect to it. Config: deploy/zenoh/router.json5 (one machine: loopback, port
7447) unless --zenoh-config / --listen say otherwise. On a robot with a laptop:
`--zenoh-config deploy/zenoh/robot-router.json5` (loopback for the robot's services, mutual TLS
on port 7448 for the laptop, access control); its TLS files are found in --tls-dir.
"""

from __future__ import annotations

import argparse
import json
import sys

from shared.bus import DEFAULT_TLS_DIR, DEPLOY_DIR, TLS_DIR_ENV, ZenohOptions, flatten_endpoints, zenoh_config
from shared.config import ConfigError
from shared.procs import stop_on_signals, wait_until


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hexapod router", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--zenoh-config", metavar="FILE.json5", default=str(DEPLOY_DIR / "zenoh" / "router.json5"),
                   help="Zenoh config (default: deploy/zenoh/router.json5)")
    p.add_argument("--listen", metavar="ENDPOINT", action="append", default=None,
                   help="endpoint to listen on, repeatable (default from the config: tcp/127.0.0.1:7447)")
    p.add_argument("--connect", metavar="ENDPOINT", action="append", default=None,
                   help="other routers to connect to, repeatable")
    p.add_argument("--tls-dir", metavar="DIR", default=None,
                   help=f"folder of the TLS files the config names (default: ${TLS_DIR_ENV}, else "
                        f"{DEFAULT_TLS_DIR.relative_to(DEPLOY_DIR.parent)})")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import zenoh

    opts = ZenohOptions(config_file=args.zenoh_config, mode="router",
                        listen=tuple(args.listen) if args.listen else None,
                        connect=tuple(args.connect) if args.connect else None, tls_dir=args.tls_dir)
    try:
        conf = zenoh_config(opts)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        session = zenoh.open(conf)
    except Exception as exc:  # noqa: BLE001 - zenoh.ZError (port in use, bad endpoint)
        print(f"error: cannot start the Zenoh router: {exc}", file=sys.stderr)
        return 1
    stop = stop_on_signals()
    listen = args.listen or flatten_endpoints(json.loads(conf.get_json("listen/endpoints") or "[]"))
    print(f"hexapod router: listening on {', '.join(listen)} (zid {session.zid()})", flush=True)
    wait_until(stop)
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
