"""Who is asking: a user token, a worker token, or a share link's read-only token.

Tokens are 256-bit random strings (``secrets.token_urlsafe(32)``); only their SHA-256 is
stored, so a stolen database holds no usable token, and lookups are by hash (an equality
on a digest the caller cannot steer toward a prefix, so no timing leak of the token).
"""

import hashlib
import json
import secrets
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from sqlalchemy import select

from db.engine import Database
from db.models import ApiToken, ShareLink, TokenKind

TOKEN_BYTES = 32


def new_token() -> str:
    return secrets.token_urlsafe(TOKEN_BYTES)


def digest(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


@dataclass(frozen=True)
class Principal:
    """``kind`` is user, worker or share; a share principal reads one experiment only."""

    kind: Literal["user", "worker", "share"]
    experiment_id: int | None = None

    @property
    def can_write(self) -> bool:
        return self.kind == "user"


def resolve(db: Database, token: str) -> Principal | None:
    """The principal a bearer token stands for, or None."""
    hashed = digest(token)
    with db.read() as session:
        api = session.scalars(
            select(ApiToken).where(ApiToken.token_hash == hashed, ApiToken.revoked.is_(False))
        ).first()
        if api is not None:
            return Principal("user" if api.kind is TokenKind.user else "worker")
        share = session.scalars(
            select(ShareLink).where(ShareLink.token_hash == hashed, ShareLink.revoked.is_(False))
        ).first()
        if share is not None and (share.expires_at is None or share.expires_at > time.time()):
            return Principal("share", share.experiment_id)
    return None


def ensure_tokens(
    db: Database, data_dir: Path, user: str | None, worker: str | None
) -> dict[str, str]:
    """The user and worker tokens: given ones are registered; missing ones are generated once
    and kept (mode 0600) in ``data_dir/tokens.json`` so that restarts keep them."""
    path = data_dir / "tokens.json"
    kept: dict[str, str] = json.loads(path.read_text()) if path.exists() else {}
    tokens = {
        "user": user or kept.get("user") or new_token(),
        "worker": worker or kept.get("worker") or new_token(),
    }
    if tokens != kept and not (user and worker):
        data_dir.mkdir(parents=True, exist_ok=True)
        partial = path.with_suffix(".partial")
        partial.write_text(json.dumps({k: v for k, v in tokens.items()}))
        partial.chmod(0o600)
        partial.replace(path)
    with db.write() as session:
        for kind, token in tokens.items():
            hashed = digest(token)
            exists = session.scalars(select(ApiToken).where(ApiToken.token_hash == hashed)).first()
            if exists is None:
                session.add(
                    ApiToken(
                        name=f"default {kind}",
                        kind=TokenKind(kind),
                        token_hash=hashed,
                        created_at=time.time(),
                        revoked=False,
                    )
                )
    return tokens
