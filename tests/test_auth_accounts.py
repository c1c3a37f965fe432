"""storage.accounts on a real store: tokens scoped and revocable, scrypt passwords, sessions, throttling."""
from __future__ import annotations

import pytest

from storage import Store, StoreError
from storage.accounts import MAX_FAILURES_PER_NAME, Accounts, RateLimited


@pytest.fixture()
def store(tmp_path):
    with Store.open(tmp_path / "data") as store:
        store.create_environment("floor-1")
        store.create_environment("floor-2")
        yield store


def test_tokens_are_scoped_hashed_and_revocable(store):
    accounts = Accounts(store)
    token_id, token = accounts.create_token("giraff-x", ["floor-1"])
    robot = accounts.verify_token(token)
    assert robot.robot == "giraff-x" and robot.environment_names == ("floor-1",)
    assert robot.environment_ids == {store.environment("floor-1").id}
    secret = token.split("_", 2)[2]
    stored = store.db.execute("SELECT salt, hash FROM tokens").fetchall()
    assert all(secret not in value for row in stored for value in row)  # only a hash is kept
    assert accounts.verify_token(token[:-1] + ("A" if token[-1] != "A" else "B")) is None
    assert accounts.verify_token(f"dq_{token_id + 1}_{secret}") is None
    assert accounts.verify_token("garbage") is None
    accounts.revoke_token(token_id)
    assert accounts.verify_token(token) is None
    assert accounts.tokens()[0]["revoked"] is True
    with pytest.raises(StoreError, match="no environment named 'nowhere'"):
        accounts.create_token("giraff-x", ["nowhere"])
    assert len(accounts.tokens()) == 1  # the refused token left no row
    with pytest.raises(StoreError, match="no token with id 99"):
        accounts.revoke_token(99)


def test_passwords_sessions_and_expiry(store):
    accounts = Accounts(store)
    assert not accounts.has_users()
    user = accounts.add_user("ana", "correct horse")
    assert accounts.has_users()
    (stored_hash,) = store.db.execute("SELECT hash FROM users").fetchone()
    assert stored_hash.startswith("scrypt$16384$8$1$") and "correct" not in stored_hash
    with pytest.raises(StoreError, match="exists already"):
        accounts.add_user("ana", "another password")
    with pytest.raises(StoreError, match="too short"):
        accounts.add_user("bo", "short")
    assert accounts.login("ana", "wrong password") is None
    assert accounts.login("ana", "correct horse") == user
    cookie = accounts.create_session(user)
    assert accounts.session_user(cookie) == user
    later = Accounts(store, clock=lambda: 4e9)  # long after the session's 12 hours
    assert later.session_user(cookie) is None
    accounts.end_session(cookie)
    assert accounts.session_user(cookie) is None


def test_failed_logins_are_throttled_per_name(store):
    clock = [1_000_000.0]
    accounts = Accounts(store, clock=lambda: clock[0])
    accounts.add_user("ana", "correct horse")
    for _ in range(MAX_FAILURES_PER_NAME):
        assert accounts.login("ana", "guess", remote="10.0.0.9") is None
    with pytest.raises(RateLimited) as refused:
        accounts.login("ana", "correct horse", remote="10.0.0.9")  # right password, still refused
    assert 0 < refused.value.retry_after_s <= 301
    clock[0] += 301
    assert accounts.login("ana", "correct horse", remote="10.0.0.9") is not None


def test_last_used_is_recorded_at_most_once_a_minute(store):
    clock = [2_000_000_000.0]
    accounts = Accounts(store, clock=lambda: clock[0])
    token_id, _ = accounts.create_token("giraff-x", ["floor-1"])
    accounts.touch_token(token_id)
    first = accounts.tokens()[0]["last_used"]
    clock[0] += 30
    accounts.touch_token(token_id)
    assert accounts.tokens()[0]["last_used"] == first
    clock[0] += 31
    accounts.touch_token(token_id)
    assert accounts.tokens()[0]["last_used"] > first
