"""Who may talk to the server: robots' upload tokens and technicians' logins and sessions.

Only hashes are stored. Robot tokens and session cookies are 256-bit random strings, so a salted
SHA-256 is enough for them (nothing to brute-force); passwords are human-chosen and go through
scrypt. A token reads `dq_<id>_<secret>`: the id finds the row, the secret is checked against its
hash in constant time. Failed logins are counted per user name (and per remote address) and a
name with too many recent failures is refused for a while, right password or not.
"""
from __future__ import annotations

import hashlib
import hmac
import re
import secrets
import time
from dataclasses import dataclass
from typing import Callable

from storage.clock import utc
from storage.errors import AlreadyExists, StoreError

# scrypt cost: ~16 MiB and ~50 ms per check on a laptop core (RFC 7914's interactive setting).
SCRYPT_N, SCRYPT_R, SCRYPT_P, SCRYPT_LEN = 2**14, 8, 1, 32
SESSION_TTL_S = 12 * 3600          # a working day on site
LOGIN_WINDOW_S = 300               # failures older than this are forgotten
MAX_FAILURES_PER_NAME = 5
MAX_FAILURES_PER_REMOTE = 20
MIN_PASSWORD_LENGTH = 8
TOUCH_INTERVAL_S = 60            # how stale a token's last_used may get
NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
TOKEN_PATTERN = re.compile(r"^dq_([0-9]+)_([A-Za-z0-9_-]{20,})$")


class RateLimited(StoreError):
    """Too many failed logins; `retry_after_s` says when to try again."""

    def __init__(self, message: str, retry_after_s: int) -> None:
        super().__init__(message)
        self.retry_after_s = retry_after_s


@dataclass(frozen=True)
class RobotToken:
    """A valid, unrevoked robot token: which robot, which environments it may write to."""

    id: int
    robot: str
    environment_ids: frozenset[int]
    environment_names: tuple[str, ...]


@dataclass(frozen=True)
class User:
    id: int
    name: str


def _sha256(*parts: str) -> str:
    return hashlib.sha256("\x00".join(parts).encode()).hexdigest()


def _scrypt(password: str, salt: str, n: int = SCRYPT_N, r: int = SCRYPT_R, p: int = SCRYPT_P) -> str:
    digest = hashlib.scrypt(password.encode(), salt=bytes.fromhex(salt), n=n, r=r, p=p,
                            maxmem=256 * 1024 * 1024, dklen=SCRYPT_LEN)
    return f"scrypt${n}${r}${p}${digest.hex()}"


def check_name(kind: str, name: str) -> str:
    if not isinstance(name, str) or not NAME_PATTERN.match(name):
        raise StoreError(
            f"{kind} name {name!r} is not valid: use 1-64 letters, digits, '.', '_' or '-', "
            "starting with a letter or digit"
        )
    return name


class Accounts:
    """Tokens, users and sessions over a Store's database (`store.db`, one per thread)."""

    def __init__(self, store, *, clock: Callable[[], float] = time.time) -> None:
        self.store = store
        self.clock = clock  # injectable so tests can expire sessions without sleeping

    @property
    def _conn(self):
        return self.store.db.conn

    def _environment_ids(self, names: list[str]) -> list[tuple[int, str]]:
        found = []
        for name in names:
            row = self._conn.execute("SELECT id FROM environments WHERE name = ?", (name,)).fetchone()
            if row is None:
                raise StoreError(f"no environment named {name!r}; create it with `doorqual env create {name}`")
            found.append((row[0], name))
        return found

    # -- robot tokens ---------------------------------------------------------------------

    def create_token(self, robot: str, environments: list[str]) -> tuple[int, str]:
        """A new token for `robot`, allowed to write to `environments`; returns (id, token).

        The token is shown to the caller once: only its salted hash is kept.
        """
        check_name("robot", robot)
        if not environments:
            raise StoreError("a robot token needs at least one environment: pass --env NAME")
        secret, salt = secrets.token_urlsafe(32), secrets.token_hex(16)
        with self.store.transaction():
            envs = self._environment_ids(environments)
            cursor = self._conn.execute(
                "INSERT INTO tokens (robot, salt, hash, created) VALUES (?, ?, ?, ?)",
                (robot, salt, _sha256(salt, secret), utc(at=self.clock())),
            )
            token_id = cursor.lastrowid
            self._conn.executemany(
                "INSERT INTO token_environments (token_id, environment_id) VALUES (?, ?)",
                [(token_id, env_id) for env_id, _ in envs],
            )
        return token_id, f"dq_{token_id}_{secret}"

    def verify_token(self, token: str) -> RobotToken | None:
        """The token's robot and environments, or None when it is unknown, wrong or revoked."""
        match = TOKEN_PATTERN.match(token or "")
        if match is None:
            return None
        token_id, secret = int(match.group(1)), match.group(2)
        row = self._conn.execute(
            "SELECT robot, salt, hash, revoked FROM tokens WHERE id = ?", (token_id,)
        ).fetchone()
        if row is None or not hmac.compare_digest(_sha256(row[1], secret), row[2]) or row[3]:
            return None
        envs = self._conn.execute(
            "SELECT e.id, e.name FROM token_environments t JOIN environments e ON e.id = t.environment_id "
            "WHERE t.token_id = ? ORDER BY e.name",
            (token_id,),
        ).fetchall()
        return RobotToken(token_id, row[0], frozenset(e[0] for e in envs), tuple(e[1] for e in envs))

    def touch_token(self, token_id: int) -> None:
        """Record that the token was used; at most once a minute (each write is an fsync)."""
        now = self.clock()
        self._conn.execute(
            "UPDATE tokens SET last_used = ? WHERE id = ? AND (last_used IS NULL OR last_used < ?)",
            (utc(at=now), token_id, utc(at=now - TOUCH_INTERVAL_S)),
        )

    def revoke_token(self, token_id: int) -> None:
        cursor = self._conn.execute("UPDATE tokens SET revoked = 1 WHERE id = ?", (token_id,))
        if cursor.rowcount == 0:
            raise StoreError(f"no token with id {token_id}; `doorqual token list` shows them")

    def tokens(self) -> list[dict]:
        """Every token (never its secret): id, robot, environments, created, last_used, revoked."""
        rows = self._conn.execute(
            "SELECT t.id, t.robot, t.created, t.last_used, t.revoked, "
            "  (SELECT group_concat(e.name, ',') FROM token_environments te "
            "   JOIN environments e ON e.id = te.environment_id WHERE te.token_id = t.id) "
            "FROM tokens t ORDER BY t.id"
        ).fetchall()
        return [
            {"id": r[0], "robot": r[1], "environments": sorted((r[5] or "").split(",")) if r[5] else [],
             "created": r[2], "last_used": r[3], "revoked": bool(r[4])}
            for r in rows
        ]

    # -- technicians ------------------------------------------------------------------------

    def has_users(self) -> bool:
        return self._conn.execute("SELECT 1 FROM users LIMIT 1").fetchone() is not None

    def add_user(self, name: str, password: str) -> User:
        check_name("user", name)
        if len(password) < MIN_PASSWORD_LENGTH:
            raise StoreError(f"the password is too short: use at least {MIN_PASSWORD_LENGTH} characters")
        salt = secrets.token_hex(16)
        try:
            cursor = self._conn.execute(
                "INSERT INTO users (name, salt, hash, created) VALUES (?, ?, ?, ?)",
                (name, salt, _scrypt(password, salt), utc(at=self.clock())),
            )
        except Exception as error:
            if "UNIQUE" in str(error):
                raise AlreadyExists(f"a user named {name!r} exists already; pick another name") from None
            raise
        return User(cursor.lastrowid, name)

    def users(self) -> list[dict]:
        rows = self._conn.execute("SELECT id, name, created, last_login FROM users ORDER BY name").fetchall()
        return [{"id": r[0], "name": r[1], "created": r[2], "last_login": r[3]} for r in rows]

    def login(self, name: str, password: str, *, remote: str = "") -> User | None:
        """The user when name and password match, else None; raises RateLimited when throttled."""
        now = self.clock()
        since = now - LOGIN_WINDOW_S
        by_name, first_name = self._conn.execute(
            "SELECT count(*), min(at) FROM login_attempts WHERE name = ? AND ok = 0 AND at > ?", (name, since)
        ).fetchone()
        by_remote, first_remote = self._conn.execute(
            "SELECT count(*), min(at) FROM login_attempts WHERE remote = ? AND ok = 0 AND at > ?",
            (remote, since),
        ).fetchone()
        if by_name >= MAX_FAILURES_PER_NAME or (remote and by_remote >= MAX_FAILURES_PER_REMOTE):
            oldest = first_name if by_name >= MAX_FAILURES_PER_NAME else first_remote
            wait = max(1, int(oldest + LOGIN_WINDOW_S - now) + 1)
            raise RateLimited(f"too many failed logins; try again in {wait} s", wait)
        row = self._conn.execute("SELECT id, salt, hash FROM users WHERE name = ?", (name,)).fetchone()
        if row is None:
            _scrypt(password, "00" * 16)  # same cost as a real check: don't reveal which names exist
            ok = False
        else:
            n, r, p = (int(v) for v in row[2].split("$")[1:4])
            ok = hmac.compare_digest(_scrypt(password, row[1], n, r, p), row[2])
        with self.store.transaction():
            self._conn.execute(
                "INSERT INTO login_attempts (name, remote, at, ok) VALUES (?, ?, ?, ?)", (name, remote, now, int(ok))
            )
            self._conn.execute("DELETE FROM login_attempts WHERE at < ?", (now - 10 * LOGIN_WINDOW_S,))
            if ok:
                self._conn.execute("UPDATE users SET last_login = ? WHERE id = ?", (utc(at=now), row[0]))
        return User(row[0], name) if ok else None

    # -- sessions -----------------------------------------------------------------------------

    def create_session(self, user: User, *, ttl_s: float = SESSION_TTL_S) -> str:
        """A new session cookie value for `user` (only its hash is stored)."""
        value = secrets.token_urlsafe(32)
        now = self.clock()
        self._conn.execute(
            "INSERT INTO sessions (user_id, hash, created, expires) VALUES (?, ?, ?, ?)",
            (user.id, _sha256(value), now, now + ttl_s),
        )
        return value

    def session_user(self, value: str | None) -> User | None:
        """The user of a live session cookie, else None (unknown or expired)."""
        if not value or len(value) > 200:
            return None
        row = self._conn.execute(
            "SELECT u.id, u.name, s.expires FROM sessions s JOIN users u ON u.id = s.user_id WHERE s.hash = ?",
            (_sha256(value),),
        ).fetchone()
        if row is None or row[2] <= self.clock():
            return None
        return User(row[0], row[1])

    def end_session(self, value: str | None) -> None:
        if value:
            self._conn.execute("DELETE FROM sessions WHERE hash = ?", (_sha256(value),))
