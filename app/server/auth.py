"""Who is asking: a robot (bearer token), a technician (session cookie), or the local user.

The local user exists only while no technician account does and the request comes from
loopback: that is `make serve` on a laptop (DESIGN.md: the embedded default needs no login).
`doorqual serve` refuses to bind anything but loopback without an account, so a remote client
never gets the local user.
"""
from __future__ import annotations

import ipaddress
from dataclasses import dataclass

from fastapi import HTTPException, Request

from storage.accounts import Accounts, RobotToken, User

SESSION_COOKIE = "doorqual_session"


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


def identify(accounts: Accounts, headers, cookies: dict, client_host: str | None) -> Principal:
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
    if SESSION_COOKIE not in cookies and is_loopback(client_host) and not accounts.has_users():
        return Principal("local", "local")
    if SESSION_COOKIE in cookies:
        raise HTTPException(401, "your session has expired or was ended: log in again at /login")
    raise HTTPException(401, "not logged in: log in at /login, or send a robot token as `Authorization: Bearer <token>`")


def require_technician(principal: Principal) -> Principal:
    if not principal.is_technician:
        raise HTTPException(403, f"robot tokens cannot do this (robot {principal.name!r}); log in as a technician")
    return principal


def current(request: Request) -> Principal:
    """FastAPI dependency: the caller of this HTTP request."""
    accounts: Accounts = request.app.state.accounts
    host = request.client.host if request.client else None
    return identify(accounts, request.headers, request.cookies, host)


def technician(request: Request) -> Principal:
    """FastAPI dependency: the caller, who must be a technician."""
    return require_technician(current(request))
