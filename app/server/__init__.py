"""The remote server: the HTTP API under /api/v1/, logins, and the authenticating proxy to viser."""
from app.server.app import create_app

__all__ = ["create_app"]
