"""Who is asking: a robot (bearer token), a technician (session cookie), or the local user.

The local user — every right, no login — exists only when the person who started the server
chose it (`doorqual serve --demo` or `--no-login`), no technician account exists, the request
comes from loopback, and it carries no forwarding header. The last rule is for a reverse
proxy on the same host: every request it passes on comes from loopback, and even nginx's
plain `proxy_pass` (no X-Forwarded-For) sends other headers that a browser never sends
directly, such as X-Real-IP when configured; a request that says it was forwarded must log in.
`doorqual serve` refuses to bind anything but loopback without an account.
"""
from __future__ import annotations

import ipaddress
from dataclasses import dataclass

from fastapi import HTTPException, Request

from storage.accounts import Accounts, RobotToken, User

SESSION_COOKIE = "doorqual_session"
FORWARDING_HEADERS = ("forwarded", "x-real-ip", "via")   # and every x-forwarded-* header


def was_forwarded(headers) -> bool:
    """True when a proxy says it passed this request on."""
    return any(name.lower() in FORWARDING_HEADERS or name.lower().startswith("x-forwarded-") for name in headers.keys())


@dataclass(frozen=True)
class Principal:
    """The authenticated caller. Technicians (and the local user) may do everything; robots
    may read and write only the environments their token names."""

    kind: str                         # "robot" | "technician" | "local"
    name: str                         # robot name or user name
    token: RobotToken | None = None

    @property
    def is_technician(self) -> bool:
        return self.kind in ("technician", "local")

    def may_use(self, environment_id: int) -> bool:
        return self.is_technician or (self.token is not None and environment_id in self.token.environment_ids)


def is_loopback(host: str | None) -> bool:
    try:
        return host is not None and ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def session_user(accounts: Accounts, request_cookies: dict) -> User | None:
    return accounts.session_user(request_cookies.get(SESSION_COOKIE))


def identify(accounts: Accounts, headers, cookies: dict, client_host: str | None,
             local_mode: bool = False) -> Principal:
    """The caller of a request (HTTP or websocket); HTTPException 401 when there is none.

    A bearer token that is present but wrong is refused even when a cookie would do: a robot
    with a bad token should hear about it, not be let in some other way.
    """
    authorization = headers.get("authorization")
    if authorization is not None:
        scheme, _, token = authorization.partition(" ")
        if scheme.lower() != "bearer" or not token.strip():
            raise HTTPException(401, "malformed Authorization header: send `Authorization: Bearer <token>`")
        robot = accounts.verify_token(token.strip())
        if robot is None:
            raise HTTPException(
                401, "unknown or revoked token: ask for a new one (`doorqual token create --robot NAME --env ENV`)"
            )
        accounts.touch_token(robot.id)
        return Principal("robot", robot.robot, robot)
    user = session_user(accounts, cookies)
    if user is not None:
        return Principal("technician", user.name)
    if (local_mode and SESSION_COOKIE not in cookies and is_loopback(client_host)
            and not was_forwarded(headers) and not accounts.has_users()):
        return Principal("local", "local")
    if local_mode and is_loopback(client_host) and was_forwarded(headers) and not accounts.has_users():
        raise HTTPException(401, "this request came through a proxy, and the no-login mode is for this machine "
                                 "only: add an account (`doorqual user add NAME`) and log in at /login")
    if SESSION_COOKIE in cookies:
        raise HTTPException(401, "your session has expired or was ended: log in again at /login")
    raise HTTPException(401, "not logged in: log in at /login, or send a robot token as `Authorization: Bearer <token>`")


def require_technician(principal: Principal) -> Principal:
    if not principal.is_technician:
        raise HTTPException(403, f"robot tokens cannot do this (robot {principal.name!r}); log in as a technician")
    return principal


def caller(connection) -> Principal:
    """The caller of an HTTP request or a websocket, by the rules of its app."""
    state = connection.app.state
    host = connection.client.host if connection.client else None
    return identify(state.accounts, connection.headers, connection.cookies, host, state.local_mode)


def current(request: Request) -> Principal:
    """FastAPI dependency: the caller of this HTTP request."""
    return caller(request)


def technician(request: Request) -> Principal:
    """FastAPI dependency: the caller, who must be a technician."""
    return require_technician(current(request))
