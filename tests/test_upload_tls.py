"""Behind TLS: a robot trusts the site's own CA with --ca-cert, an unknown certificate is one
clear line, and a technician's session cookie is Secure. Certificates made here with openssl."""
from __future__ import annotations

import shutil
import subprocess

import httpx
import pytest

from app.cli import main
from app.server import create_app
from storage.accounts import Accounts
from tests.server_support import LiveServer, jpeg


def _openssl(*args: str, cwd) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


@pytest.fixture()
def tls(tmp_path):
    if shutil.which("openssl") is None:
        pytest.skip("needs the openssl command to make test certificates")
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem",
             "-days", "1", "-subj", "/CN=doorqual test CA", cwd=tmp_path)
    _openssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "server.key", "-out", "server.csr",
             "-subj", "/CN=127.0.0.1", cwd=tmp_path)
    (tmp_path / "san.cnf").write_text("subjectAltName=IP:127.0.0.1\n")
    _openssl("x509", "-req", "-in", "server.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
             "-out", "server.pem", "-days", "1", "-extfile", "san.cnf", cwd=tmp_path)
    app = create_app(tmp_path / "data")
    store = app.state.store
    store.create_environment("floor-1")
    accounts = Accounts(store)
    accounts.add_user("ana", "correct horse")
    _, token = accounts.create_token("giraff-x", ["floor-1"])
    live = LiveServer(app, ssl_certfile=str(tmp_path / "server.pem"), ssl_keyfile=str(tmp_path / "server.key"))
    live.start()
    yield live.url, token, tmp_path / "ca.pem", store
    live.stop()
    store.close()


def test_upload_over_tls_with_the_site_ca(tls, tmp_path, capsys):
    url, token, ca, store = tls
    folder = tmp_path / "run"
    folder.mkdir()
    for i in range(3):
        (folder / f"{i}.jpg").write_bytes(jpeg(300 + i))
    assert main(["upload", str(folder), "--server", url, "--token", token, "--env", "floor-1",
                 "--retries", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert "cannot reach the server" in err and len(err.splitlines()) == 1  # unknown CA: refused
    assert main(["upload", str(folder), "--server", url, "--token", token, "--env", "floor-1",
                 "--ca-cert", str(ca)]) == 0
    assert len(store.captures(store.environment("floor-1").id)) == 3


def test_session_cookie_is_secure_over_tls(tls):
    url, _, ca, _ = tls
    import ssl

    answer = httpx.post(url + "/api/v1/login", json={"name": "ana", "password": "correct horse"},
                        verify=ssl.create_default_context(cafile=str(ca)))
    cookie = answer.headers["set-cookie"]
    assert answer.status_code == 200 and "Secure" in cookie and "HttpOnly" in cookie
