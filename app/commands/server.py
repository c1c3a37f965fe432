"""Server commands: serve, token create/revoke/list, user add, upload."""
from __future__ import annotations

import argparse
import getpass
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

from app.errors import UsageError

DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8080
WORKER_STOP_TIMEOUT_S = 15


def register(subparsers, common: argparse.ArgumentParser) -> None:
    serve = subparsers.add_parser("serve", parents=[common], help="run the API, the labelling UI and a worker")
    serve.add_argument("--demo", action="store_true",
                       help="add the demo building first (simulated once); implies --no-login")
    serve.add_argument("--no-login", action="store_true",
                       help="while no account exists, requests from this machine need no login "
                            "(never those through a proxy)")
    serve.add_argument("--host", default=DEFAULT_HOST,
                       help="address to listen on (default 127.0.0.1; any other needs a `doorqual user add` account)")
    serve.add_argument("--port", type=int, default=DEFAULT_PORT, help="port (default 8080)")
    serve.add_argument("--no-worker", action="store_true", help="don't start a worker process")
    serve.add_argument("--ray", default=None, metavar="auto|ADDRESS",
                       help="the worker runs its jobs' compute on this Ray cluster (`doorqual worker --ray`)")
    serve.add_argument("--device", default="auto", metavar="DEVICE",
                       help="where the worker trains and evaluates (`doorqual worker --device`; default auto)")
    serve.set_defaults(func=serve_command)

    token = subparsers.add_parser("token", help="robot upload tokens")
    token_commands = token.add_subparsers(dest="token_command", required=True)
    create = token_commands.add_parser("create", parents=[common], help="make a token (printed once)")
    create.add_argument("--robot", required=True, help="the robot's name, e.g. giraff-x")
    create.add_argument("--env", required=True, action="append", metavar="ENV",
                        help="an environment the token may upload to (repeat for more)")
    create.set_defaults(func=token_create)
    revoke = token_commands.add_parser("revoke", parents=[common], help="revoke a token by id")
    revoke.add_argument("id", type=int, help="the token's id (see `doorqual token list`)")
    revoke.set_defaults(func=token_revoke)
    listing = token_commands.add_parser("list", parents=[common], help="list tokens (never their secrets)")
    listing.set_defaults(func=token_list)

    user = subparsers.add_parser("user", help="technician accounts")
    user_commands = user.add_subparsers(dest="user_command", required=True)
    add = user_commands.add_parser("add", parents=[common], help="add a technician (asks for the password)")
    add.add_argument("name")
    add.add_argument("--password-stdin", action="store_true",
                     help="read the password from the first line of stdin (for scripts)")
    add.set_defaults(func=user_add)
    users = user_commands.add_parser("list", parents=[common], help="list technicians")
    users.set_defaults(func=user_list)

    send = subparsers.add_parser("upload", parents=[common], help="send a folder of images or a bag to a server")
    send.add_argument("source", metavar="DIR|BAG")
    send.add_argument("--server", required=True, metavar="URL", help="e.g. https://doorqual.example:8080")
    send.add_argument("--token", default=os.environ.get("DOORQUAL_TOKEN"),
                      help="robot token (default $DOORQUAL_TOKEN)")
    send.add_argument("--env", required=True, metavar="NAME")
    send.add_argument("--topic", default=None,
                      help="bag image topic, e.g. /camera/rgb/image_raw (default: the bag's only one)")
    send.add_argument("--ca-cert", default=None, metavar="PEM",
                      help="trust this CA for an https --server with its own certificate authority")
    send.add_argument("--fps", type=float, default=1.0, help="bag frames per second to take (default 1)")
    send.add_argument("--pose-topic", default=None, help="bag odometry/localisation topic (default: found)")
    send.add_argument("--workers", type=int, default=4, help="parallel uploads (default 4)")
    send.add_argument("--retries", type=int, default=5, help="retries per request on network errors and 5xx")
    send.add_argument("--no-progress", action="store_true", help="no progress bar")
    send.set_defaults(func=upload_command)


def _accounts(args):
    from storage import Store
    from storage.accounts import Accounts

    return Accounts(Store.open(args.data))


def token_create(args) -> None:
    from app.cli import emit

    accounts = _accounts(args)
    token_id, token = accounts.create_token(args.robot, args.env)
    emit(args, {"id": token_id, "robot": args.robot, "environments": sorted(args.env), "token": token},
         f"token {token_id} for robot {args.robot} ({', '.join(args.env)}):\n{token}\n"
         "(shown once: store it on the robot; `doorqual token revoke "
         f"{token_id}` withdraws it)")


def token_revoke(args) -> None:
    from app.cli import emit

    _accounts(args).revoke_token(args.id)
    emit(args, {"id": args.id, "revoked": True}, f"token {args.id} revoked")


def token_list(args) -> None:
    from app.cli import emit

    tokens = _accounts(args).tokens()
    lines = [f"{t['id']:>4}  {t['robot']:<20} {','.join(t['environments']):<30} "
             f"{'revoked' if t['revoked'] else 'active':<8} last used {t['last_used'] or 'never'}" for t in tokens]
    emit(args, tokens, "\n".join(lines) or "no tokens yet: `doorqual token create --robot NAME --env ENV`")


def _read_password(from_stdin: bool) -> str:
    if from_stdin or not sys.stdin.isatty():
        line = sys.stdin.readline()
        if not line:
            raise UsageError("no password on stdin: pipe one line, or run `doorqual user add NAME` in a terminal")
        return line.rstrip("\r\n")
    first = getpass.getpass("password: ")
    if getpass.getpass("again: ") != first:
        raise UsageError("the two passwords differ; run the command again")
    return first


def user_add(args) -> None:
    from app.cli import emit

    accounts = _accounts(args)
    user = accounts.add_user(args.name, _read_password(args.password_stdin))
    emit(args, {"id": user.id, "name": user.name}, f"user {user.name} added; log in at the server's /login")


def user_list(args) -> None:
    from app.cli import emit

    users = _accounts(args).users()
    emit(args, users, "\n".join(f"{u['name']:<20} last login {u['last_login'] or 'never'}" for u in users)
         or "no users yet: `doorqual user add NAME`")


def upload_command(args) -> int:
    from app.cli import emit
    from app.upload import upload

    if not args.token:
        raise UsageError("no token: pass --token T or set $DOORQUAL_TOKEN (`doorqual token create` on the server)")
    if not args.server.startswith(("http://", "https://")):
        raise UsageError(f"--server {args.server!r} must be a URL such as http://127.0.0.1:8080")
    if args.ca_cert is not None and not Path(args.ca_cert).is_file():
        raise UsageError(f"--ca-cert {args.ca_cert} is not a file; give the site CA's PEM certificate")
    if args.workers < 1 or args.retries < 0:
        raise UsageError("--workers must be at least 1 and --retries at least 0")
    summary = upload(args.source, args.server, args.token, args.env, topic=args.topic, fps=args.fps,
                     pose_topic=args.pose_topic, workers=args.workers, retries=args.retries,
                     progress=False if args.no_progress or args.json else None, ca_cert=args.ca_cert)
    emit(args, summary.to_dict(), summary.text())
    return 1 if summary.failed else 0


# --- serve -------------------------------------------------------------------------------------

def check_bind(host: str, has_users: bool, local_mode: bool) -> None:
    """Refuse to listen beyond loopback without a login account, and to serve with no way in."""
    from app.server.auth import is_loopback

    if not (host == "localhost" or is_loopback(host)):
        if not has_users:
            raise UsageError(f"listening on {host} needs a technician account first: run `doorqual user add NAME`, "
                             "or serve on 127.0.0.1")
    elif not has_users and not local_mode:
        raise UsageError("no technician account yet, so nobody could log in: run `doorqual user add NAME`, or "
                         "`doorqual serve --no-login` to label on this machine without one")


def _start_worker(data: str, ray_address: str | None = None, device: str = "auto") -> subprocess.Popen:
    ray = ["--ray", ray_address] if ray_address else []
    return subprocess.Popen([sys.executable, "-m", "app.cli", "worker", "--data", data, "--device", device, *ray])


def _stop_worker(worker: subprocess.Popen | None) -> None:
    if worker is None or worker.poll() is not None:
        return
    worker.send_signal(signal.SIGTERM)
    try:
        worker.wait(WORKER_STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        worker.kill()
        worker.wait()


def _family(host: str) -> socket.AddressFamily:
    return socket.AF_INET6 if ":" in host else socket.AF_INET


def serve_command(args) -> None:
    import uvicorn

    from app.demo import ensure_demo
    from app.server import create_app
    from app.ui import start_ui
    from storage import Store
    from storage.accounts import Accounts

    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port {args.port} is not a TCP port (0-65535)")
    if args.ray and args.no_worker:
        raise UsageError("--ray is for the worker that serve starts; leave out --no-worker, or give --ray "
                         "to the `doorqual worker` you run yourself")
    store = Store.open(args.data)
    local_mode = args.demo or args.no_login
    has_users = Accounts(store).has_users()
    check_bind(args.host, has_users, local_mode)
    try:  # bound first, so a busy port is one clear line before anything starts
        sock = socket.create_server((args.host, args.port), family=_family(args.host))
    except OSError as error:
        store.close()
        raise UsageError(f"cannot listen on {args.host}:{args.port} ({error.strerror}); pick another --port") from None
    # uvicorn stops gracefully on SIGTERM and then re-raises it to the handler it found; make that
    # handler an orderly exit so the UI and the worker are stopped below (SIGINT already is one).
    previous_sigterm = signal.signal(signal.SIGTERM, _exit_cleanly)
    ui = worker = None
    try:
        if args.demo:
            env = ensure_demo(store)
            sys.stderr.write(f"doorqual serve: demo environment {env.name!r} ready\n")
        ui = start_ui(Path(args.data), port=0)
        worker = None if args.no_worker else _start_worker(args.data, args.ray, args.device)
        app = create_app(args.data, ui_port=ui.port, local_mode=local_mode)
        server = uvicorn.Server(uvicorn.Config(app, log_level="warning", proxy_headers=True))
        shown = "127.0.0.1" if args.host in ("0.0.0.0", "::") else args.host
        shown = f"[{shown}]" if ":" in shown else shown
        if local_mode and not has_users:
            sys.stderr.write("doorqual serve: no login for requests from this machine (--demo / --no-login); "
                             "requests through a proxy or from elsewhere must log in\n")
        sys.stdout.write(f"doorqual is serving {args.data}: open http://{shown}:{sock.getsockname()[1]}/\n")
        sys.stdout.flush()
        server.run(sockets=[sock])  # returns after Ctrl+C / SIGTERM (uvicorn handles both)
    finally:
        _stop_worker(worker)
        if ui is not None:
            ui.stop()
        sock.close()
        store.close()
        signal.signal(signal.SIGTERM, previous_sigterm)


def _exit_cleanly(signum, frame) -> None:
    raise SystemExit(0)
