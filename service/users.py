"""Who may use the farm: the user directory (named client tokens, the worker token).

A farm with several users lists them in a TOML file named by
``CLFARM_TOKENS_FILE``, one table per user with the sha256 of the user's
token (never the token itself, so the file gives nobody a token) and a role::

    [users.alice]
    token_sha256 = "9f86d081884c7d659a2feaa0c55ad015a3bf4f1b2b0b822cd15d6c15b0f00a08"
    role = "client"          # client: their own jobs and assets; admin: all of them

    [users.ops]
    token_sha256 = "..."
    role = "admin"

``printf %s "$TOKEN" | sha256sum`` gives a token's hash. A user name is
lowercase letters, digits, ``-`` and ``_`` (it is part of Redis keys and of the
session cookie); ``default`` is taken by ``CLFARM_TOKEN``, which still works
alone: it is the user ``default`` (a client), who owns the jobs submitted before
users existed. Workers keep their own token, ``CLFARM_WORKER_TOKEN`` (the user
``worker``): it reads what a worker renders from (scenes, assets, photon
maps) whoever owns it, and uploads results; it lists and reads no jobs. As
before users, one token set alone (``CLFARM_TOKEN`` or ``CLFARM_WORKER_TOKEN``)
serves both the client and the worker role; beside a tokens file,
``CLFARM_WORKER_TOKEN`` is required and is only the workers'.

The API re-reads the file when it changes: every request stats it (mtime,
size, inode: a few microseconds) and parses it again only when one of them
moved, so adding, removing or rotating a user takes effect on the next
request, with no restart. A file that does not parse (or names a role that
does not exist, or gives two users one token) keeps the last good directory
and logs the error once per change; at start-up the same error stops the API,
naming the file and the field.

A token is matched by its sha256, compared with `hmac.compare_digest` against
every user's hash, always all of them, so neither the time taken nor an early
exit says which user, or how many, came close.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import os
import re
import threading
import tomllib
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger("clfarm.users")

DEFAULT_USER = "default"
"""The user of ``CLFARM_TOKEN`` (and of a farm without tokens); owner of every job from before users."""

WORKER_USER = "worker"
"""The name the worker token goes by (``GET /v1/me``)."""

ROLES = ("client", "admin")
"""Roles a tokens file can give; ``worker`` belongs to ``CLFARM_WORKER_TOKEN`` alone."""

NAME_PATTERN = re.compile(r"^[a-z0-9][a-z0-9_-]{0,63}$")
_SHA_PATTERN = re.compile(r"^[0-9a-f]{64}$")


class UsersFileError(ValueError):
    """The tokens file cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class User:
    """Who a request is. ``roles`` holds ``client``, ``admin`` (with ``client``) and/or ``worker``."""

    name: str
    roles: frozenset[str]
    token_sha256: str = ""

    @property
    def role(self) -> str:
        """The one word the dashboard and ``GET /v1/me`` show: admin, client or worker."""
        return "admin" if "admin" in self.roles else "client" if "client" in self.roles else "worker"

    @property
    def sees_everything(self) -> bool:
        """Admins: every job and asset (workers read what they render, but list nothing)."""
        return "admin" in self.roles


ANONYMOUS = User(DEFAULT_USER, frozenset({"client", "admin", "worker"}))
"""A farm without tokens is open: whoever reaches it may do anything, as before users."""


def token_sha256(token: str | bytes) -> str:
    raw = token if isinstance(token, bytes) else token.encode("latin-1", "replace")
    return hashlib.sha256(raw).hexdigest()


def owner_name(stored: str | None) -> str:
    """The user a job's stored ``owner`` field names: ``default`` for a job from before users.

    Jobs once recorded their client as ``token:<hash>`` (its token) or ``addr:<host>``
    (a farm without tokens); no user name holds a ``:``, so both forms, and a job with
    no owner at all, belong to ``default``.
    """
    if not stored or not NAME_PATTERN.match(stored):
        return DEFAULT_USER
    return stored


def parse_tokens_file(text: str, where: str) -> list[User]:
    """The users of a tokens file's text; `UsersFileError` naming ``where`` and the field."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise UsersFileError(f"{where}: not TOML: {e}") from None
    unknown = set(doc) - {"users"}
    if unknown:
        raise UsersFileError(f"{where}: {sorted(unknown)[0]}: unknown table (users are [users.<name>] tables)")
    table = doc.get("users", {})
    if not isinstance(table, dict):
        raise UsersFileError(f"{where}: users: must be a table of [users.<name>] tables")
    out: list[User] = []
    seen: dict[str, str] = {}
    for name, entry in table.items():
        field = f"users.{name}"
        if not NAME_PATTERN.match(name):
            raise UsersFileError(f"{where}: {field}: a user name is 1-64 of a-z, 0-9, '-' and '_', starting with a letter or digit")
        if name in (DEFAULT_USER, WORKER_USER):
            raise UsersFileError(
                f"{where}: {field}: the name {name!r} is reserved (CLFARM_TOKEN is 'default', CLFARM_WORKER_TOKEN 'worker')"
            )
        if not isinstance(entry, dict):
            raise UsersFileError(f"{where}: {field}: must be a table with token_sha256 and role")
        extra = set(entry) - {"token_sha256", "role"}
        if extra:
            raise UsersFileError(f"{where}: {field}.{sorted(extra)[0]}: unknown field (token_sha256, role)")
        sha, role = entry.get("token_sha256"), entry.get("role", "client")
        if not isinstance(sha, str) or not _SHA_PATTERN.match(sha.lower()):
            raise UsersFileError(f"{where}: {field}.token_sha256: must be the 64 hex digits of the token's sha256")
        if role not in ROLES:
            raise UsersFileError(f"{where}: {field}.role: must be one of {', '.join(ROLES)}, not {role!r}")
        sha = sha.lower()
        if sha in seen:
            raise UsersFileError(f"{where}: {field}.token_sha256: the same token as users.{seen[sha]}")
        seen[sha] = name
        out.append(User(name, frozenset({"client", "admin"} if role == "admin" else {"client"}), sha))
    return out


class UserDirectory:
    """The users the API knows now: the tokens file (re-read when it changes) and the env tokens."""

    def __init__(self, tokens_file: Path | None, token: str | None, worker_token: str | None):
        self.path = tokens_file
        self._fixed = self._env_users(token, worker_token, bool(tokens_file))
        self._lock = threading.Lock()
        self._stamp: tuple | None = None
        self._file_users: list[User] = []
        self._all: tuple[User, ...] = tuple(self._fixed)
        self._by_name = {u.name: u for u in self._all}
        if tokens_file is not None:
            self._reload(strict=True)

    @classmethod
    def from_settings(cls, s) -> UserDirectory:
        return cls(s.tokens_file, s.token, s.worker_token)

    @staticmethod
    def _env_users(token: str | None, worker_token: str | None, has_file: bool) -> list[User]:
        if has_file and not worker_token:
            raise UsersFileError(
                "CLFARM_TOKENS_FILE is set but CLFARM_WORKER_TOKEN is not: beside named users, workers need a token of their own"
            )
        if not token and not worker_token:
            return []
        if token and worker_token:
            users = [User(DEFAULT_USER, frozenset({"client"}), token_sha256(token))]
            if token_sha256(worker_token) != users[0].token_sha256:
                return users + [User(WORKER_USER, frozenset({"worker"}), token_sha256(worker_token))]
            return [User(DEFAULT_USER, frozenset({"client", "worker"}), users[0].token_sha256)]
        # One secret alone serves both roles (a small farm with one shared secret), as before users;
        # beside a tokens file the worker token is only the workers'.
        if has_file:
            return [User(WORKER_USER, frozenset({"worker"}), token_sha256(worker_token or ""))]
        return [User(DEFAULT_USER, frozenset({"client", "worker"}), token_sha256(token or worker_token or ""))]

    @property
    def enabled(self) -> bool:
        """False: no tokens at all, the farm is open."""
        return bool(self._fixed) or self.path is not None

    def _stat(self) -> tuple | None:
        try:
            st = os.stat(self.path)  # type: ignore[arg-type]
        except OSError:
            return None
        return (st.st_mtime_ns, st.st_size, st.st_ino, st.st_ctime_ns)

    def _reload(self, strict: bool = False) -> None:
        stamp = self._stat()
        if stamp is not None and stamp == self._stamp:
            return
        with self._lock:
            if stamp is not None and stamp == self._stamp:
                return
            where = f"CLFARM_TOKENS_FILE {self.path}"
            try:
                users = parse_tokens_file(Path(self.path).read_text(encoding="utf-8"), where)  # type: ignore[arg-type]
                taken = {u.token_sha256: u.name for u in self._fixed}
                for u in users:
                    if u.token_sha256 in taken:
                        raise UsersFileError(f"{where}: users.{u.name}.token_sha256: the same token as {taken[u.token_sha256]!r}")
            except (OSError, UnicodeDecodeError, UsersFileError) as e:
                if strict:
                    raise UsersFileError(str(e) if isinstance(e, UsersFileError) else f"{where}: cannot be read: {e}") from None
                if stamp != self._stamp:  # once per change of the file, not once per request
                    log.error("%s; keeping the %d users read before", e, len(self._file_users))
                    self._stamp = stamp
                return
            self._file_users, self._stamp = users, stamp
            self._all = tuple(self._fixed + users)
            self._by_name = {u.name: u for u in self._all}
            if not strict:
                log.info("%s: re-read, %d users", where, len(users))

    def users(self) -> tuple[User, ...]:
        if self.path is not None:
            self._reload()
        return self._all

    def match(self, token: str | bytes | None) -> User | None:
        """The user whose token this is, or None; every user's hash is compared, always."""
        users = self.users()
        if not token:
            return None
        given = token_sha256(token).encode()
        found = None
        for u in users:
            if hmac.compare_digest(given, u.token_sha256.encode()) and found is None:
                found = u
        return found

    def get(self, name: str) -> User | None:
        """The user of this name as the directory stands now (None: removed, or never was)."""
        self.users()
        return self._by_name.get(name)

    def holds(self, user: User) -> bool:
        """Whether ``user`` is still one as the directory stands now (same name, roles and token): what a
        long request checks before it sends more, so that removing a user or rotating its token also ends
        what that user opened before (an event stream). A farm without tokens holds everyone."""
        return not self.enabled or self.get(user.name) == user
