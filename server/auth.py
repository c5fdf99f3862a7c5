"""Bearer tokens with scopes (submit, review, admin) from Settings.tokens."""

from __future__ import annotations

import hashlib
import hmac
from dataclasses import dataclass

from server.errors import Forbidden, Unauthorized
from server.settings import SCOPES


@dataclass(frozen=True)
class Principal:
    """Who is calling: a stable name derived from the token (never the token) and its scopes."""

    name: str
    scopes: frozenset[str]

    def has(self, scope: str) -> bool:
        return "admin" in self.scopes or scope in self.scopes


def check_token_config(tokens: dict[str, list[str]]) -> None:
    for token, scopes in tokens.items():
        bad = sorted(set(scopes) - set(SCOPES))
        if bad:
            raise ValueError(f"token ...{token[-4:]} has unknown scopes {bad}; known: {SCOPES}")


def authenticate(header: str | None, tokens: dict[str, list[str]]) -> Principal:
    """The principal of an `Authorization: Bearer <token>` header; 401 when missing or unknown."""
    if not header:
        raise Unauthorized("missing bearer token: send 'Authorization: Bearer <token>'")
    scheme, _, token = header.partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        raise Unauthorized("malformed Authorization header: expected 'Bearer <token>'")
    token = token.strip()
    for known, scopes in tokens.items():
        if hmac.compare_digest(known.encode(), token.encode()):
            digest = hashlib.sha256(token.encode()).hexdigest()[:10]
            return Principal(name=f"token-{digest}", scopes=frozenset(scopes))
    raise Unauthorized("invalid bearer token")


def require_scope(principal: Principal, scope: str) -> Principal:
    if not principal.has(scope):
        raise Forbidden(
            f"token lacks the '{scope}' scope (has: {sorted(principal.scopes) or 'none'})"
        )
    return principal
