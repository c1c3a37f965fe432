"""The login page and the session cookie (HttpOnly, SameSite=Lax, Secure behind TLS)."""
from __future__ import annotations

import html

from fastapi import APIRouter, HTTPException, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, Response

from app.server.auth import SESSION_COOKIE
from storage.accounts import SESSION_TTL_S, Accounts, RateLimited

router = APIRouter(include_in_schema=False)

PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><meta name="viewport" content="width=device-width">
<title>doorqual — log in</title>
<style>body{{font-family:system-ui,sans-serif;max-width:22rem;margin:4rem auto;padding:0 1rem}}
label,input,button{{display:block;width:100%;margin:.3rem 0;font-size:1rem}}
input{{padding:.4rem;box-sizing:border-box}}button{{padding:.5rem}}.error{{color:#b00020}}</style>
</head><body><h1>doorqual</h1>
<form method="post" action="/login">
<label for="name">User</label><input id="name" name="name" autocomplete="username" autofocus required>
<label for="password">Password</label>
<input id="password" name="password" type="password" autocomplete="current-password" required>
<input type="hidden" name="next" value="{next}">
<button type="submit">Log in</button></form>
<p class="error" role="alert">{error}</p></body></html>
"""


def safe_next(target: str | None) -> str:
    """Only a path on this server (no scheme, no `//host`): no open redirect after login."""
    if not target or not target.startswith("/") or target.startswith("//") or "\\" in target:
        return "/"
    return target


def set_session_cookie(response: Response, request: Request, value: str) -> None:
    response.set_cookie(
        SESSION_COOKIE, value, max_age=int(SESSION_TTL_S), httponly=True, samesite="lax",
        secure=request.url.scheme == "https", path="/",
    )


async def check_login(request: Request, name: str, password: str) -> str:
    """A new session cookie value; HTTPException 401 (wrong) or 429 (throttled)."""
    accounts: Accounts = request.app.state.accounts
    remote = request.client.host if request.client else ""

    def attempt():
        user = accounts.login(name, password, remote=remote)
        return None if user is None else accounts.create_session(user)

    try:
        value = await run_in_threadpool(attempt)  # scrypt takes tens of ms: off the event loop
    except RateLimited as error:
        raise HTTPException(429, str(error), headers={"Retry-After": str(error.retry_after_s)}) from None
    if value is None:
        raise HTTPException(401, "wrong user name or password")
    return value


@router.get("/login")
async def login_page(next: str = "/", error: str = "") -> HTMLResponse:
    return HTMLResponse(PAGE.format(next=html.escape(safe_next(next)), error=html.escape(error)))


@router.post("/login")
async def login_form(request: Request) -> Response:
    form = await request.form(max_files=0, max_fields=3, max_part_size=4096)
    name, password = str(form.get("name", "")), str(form.get("password", ""))
    target = safe_next(str(form.get("next", "/")))
    try:
        value = await check_login(request, name, password)
    except HTTPException as refusal:
        page = PAGE.format(next=html.escape(target), error=html.escape(str(refusal.detail)))
        return HTMLResponse(page, status_code=refusal.status_code, headers=refusal.headers)
    response = RedirectResponse(target, status_code=303)
    set_session_cookie(response, request, value)
    return response


@router.post("/logout")
async def logout_form(request: Request) -> Response:
    await run_in_threadpool(request.app.state.accounts.end_session, request.cookies.get(SESSION_COOKIE))
    response = RedirectResponse("/login", status_code=303)
    response.delete_cookie(SESSION_COOKIE, path="/")
    return response


def logged_in(request: Request, value: str, name: str) -> JSONResponse:
    response = JSONResponse({"user": name})
    set_session_cookie(response, request, value)
    return response
