"""``swarmdeck view``: a viser live view of one run of a swarmdeck server.

    swarmdeck view --run ID [--api http://127.0.0.1:8000] [--token T] [--port 8080]
                   [--host 127.0.0.1]

Shows the run's battlefield (threat zones with their early-warning rings, sensing ranges,
targets, UAVs with their headings, trajectories), replays its stored episodes with a timeline,
follows it live through the backend's WebSocket, and charts its global reward and TEC. The
token is the admin token `swarmdeck serve` prints, or a share link's read-only token; it comes
from --token or SWARMDECK_TOKEN and never reaches the viewer's page. The viewer's page has no
login, so it binds to 127.0.0.1 unless --host says otherwise.
"""

import argparse
import asyncio
import ipaddress
import os
import signal
import socket
import sys
import threading

import viser

from backend.viewer.api import Api, ApiError
from backend.viewer.frames import FrameError
from backend.viewer.viewer import Viewer

PROG = "swarmdeck view"


class LocalViserServer(viser.ViserServer):
    """A viser server that never opens a public share tunnel: the viewer shows data that
    a token guards, so a page button (or any client's request) must not publish it."""

    def request_share_url(self, verbose: bool = True) -> str | None:
        print(f"{PROG}: refused a request to share the viewer publicly", file=sys.stderr)
        return None


def _port(text: str) -> int:
    port = int(text)
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"expected 0 to 65535, got {port}")
    return port


def _run_id(text: str) -> int:
    run_id = int(text)
    if not 1 <= run_id <= 2**62:
        raise argparse.ArgumentTypeError(f"expected a run id >= 1, got {run_id}")
    return run_id


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _bind_error(host: str) -> str | None:
    """Why viser could not listen on ``host`` (it would retry port after port, then hang)."""
    try:
        family = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)[0][0]
        with socket.create_server((host, 0), family=family):
            return None
    except OSError as error:
        return f"--host {host}: cannot listen there ({error})"


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--run", type=_run_id, required=True, help="the run's id")
    parser.add_argument(
        "--api", default="http://127.0.0.1:8000", help="the backend (default %(default)s)"
    )
    parser.add_argument(
        "--token", help="admin or share-link token (default: the SWARMDECK_TOKEN variable)"
    )
    parser.add_argument(
        "--port", type=_port, default=8080, help="viser's port (default %(default)s; 0: any)"
    )
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="viser's bind address (default %(default)s: this machine only)",
    )
    return parser.parse_args(argv)


class Announcer(threading.Thread):
    """Renews this viewer's link on the dashboard's run page every ANNOUNCE_EVERY_S seconds
    (the backend lets it lapse after 30), and withdraws it at the end."""

    def __init__(self, api: Api, run_id: int, url: str) -> None:
        super().__init__(name="announce-viewer", daemon=True)
        self.api, self.run_id, self.url = api, run_id, url
        self.stopped = threading.Event()

    def run(self) -> None:
        while not self.stopped.is_set():
            self.api.announce(self.run_id, self.url)
            self.stopped.wait(ANNOUNCE_EVERY_S)

    def stop(self) -> None:
        self.stopped.set()
        self.join(timeout=5)
        self.api.announce(self.run_id, None)


ANNOUNCE_EVERY_S = 10.0


async def _serve(viewer: Viewer) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, stop.set)
    await viewer.serve(stop)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    token = args.token or os.environ.get("SWARMDECK_TOKEN", "")
    if not token.strip():
        print(
            f"{PROG}: no token: pass --token or set SWARMDECK_TOKEN (the API token "
            "`swarmdeck serve` prints, or a share link's token)",
            file=sys.stderr,
        )
        return 2
    try:
        api = Api(args.api, token.strip())
    except ApiError as error:
        print(f"{PROG}: {error}", file=sys.stderr)
        return 2
    try:
        run = api.run(args.run)
    except ApiError as error:
        print(f"{PROG}: {error}", file=sys.stderr)
        api.close()
        return 1
    bind_error = _bind_error(args.host)
    if bind_error is not None:
        print(f"{PROG}: {bind_error}", file=sys.stderr)
        api.close()
        return 2
    if not _is_loopback(args.host):
        print(
            f"{PROG}: warning: viser serves {args.host} with no login: anyone who reaches "
            "this port sees the run",
            file=sys.stderr,
        )
    server = LocalViserServer(
        host=args.host, port=args.port, label=f"swarmdeck · run {args.run}", verbose=False
    )
    try:
        viewer = Viewer(api, server, run)
        url = f"http://{args.host}:{server.get_port()}"
        print(
            f"{PROG}: run {args.run} ({run['algo']}, {run['scenario']}) at {url}  (Ctrl-C stops)",
            flush=True,
        )
        announcer = Announcer(api, args.run, url)
        announcer.start()
        try:
            asyncio.run(_serve(viewer))
        finally:
            announcer.stop()
    except (ApiError, FrameError) as error:
        print(f"{PROG}: {error}", file=sys.stderr)
        return 1
    finally:
        server.stop()
        api.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
