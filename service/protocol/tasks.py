"""Tasks as a worker holds them, the stages of a job at submit, and fence tokens.

*Fencing*: every claim (new or takeover) gives the tile a new fence token
``f:N``, 64 random bits (16 hex digits) drawn by the claiming process (Redis's
Lua has no usable RNG) and different from the previous one. Renew, result
upload, failure and release carry the token and the worker's id, and are
refused unless both match the current claim (``w:N`` is the claimant), so a
worker presumed dead can neither ack nor overwrite the state of the worker
that took over, and no worker can complete a task it did not claim. (A
late EXR of the previous claimant, written before the atomic check, is
identical under the counter-based RNG.)

*Tickets*: each time a tile is enqueued (submit, retry, requeue) its ticket
``t:N`` increments and the entry carries it; a claim drops entries whose
ticket is not current, or whose job is no longer active (cancelled, failed,
deleted), so a stale entry never reaches a kernel. Cancel, failure and delete
also XDEL the undelivered entries of the job's unfinished tiles (the tile
hash remembers each tile's entry), so the queue depth stays true.

*Task kinds and dependencies*: a job's tasks are tiles and, for photon
mapping, photon tasks (kind ``photon``); an entry carries its ``kind`` and
every script works on any kind alike (per-kind hash ``:<kind>s``,
counts ``n_<state>`` for tiles and ``<kind>_n_<state>`` for the others). A
kind D submitted ``after`` a kind K starts with its tasks ``waiting`` (no
stream entry) and ``deps:D`` = K's task count in the job hash; the
completion script that marks a K task done decrements it, and the one that
takes it to 0 enqueues every waiting D task in the same atomic step and
moves the job's ``stage`` on (event ``stage``). A duplicate completion is
answered before the counter is touched, so it counts each task once; retry
puts unfinished D tasks back to ``waiting`` while ``deps:D`` > 0. A photon
sequence's tiles have a gate per frame instead (``lua/photon_frames.lua``):
frame i's tiles open when its own photon tasks are done (``pd:<i>`` in the
job's ``:frames`` hash), and wait again after a retry only while it is short.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Task:
    """A claimed task: what a worker renders and the fence token it reports back with.

    ``kind`` is ``tile`` (``tile`` is the tile index) or ``photon`` (``tile`` is the
    photon task's index, (frame index * passes + pass) * photon_tasks + chunk: service/protocol/photons.py).
    """

    job: str
    tile: int
    fence: str  # 16 hex digits, random (see new_fence)
    attempt: int
    stream: str
    entry_id: str
    ticket: int
    kind: str = "tile"
    samples: tuple[int, int] | None = None  # the job's sample range [first, end) when claimed (None: not read)

    @property
    def name(self) -> str:
        return f"tile {self.tile}" if self.kind == "tile" else f"{self.kind} task {self.tile}"


TASK_KINDS = ("photon", "tile")  # the Lua's KINDS: prerequisites first


@dataclass(frozen=True)
class Stage:
    """One kind of task of a job at submit: ``tasks`` of them, ``after`` the kind they wait on.

    ``label`` is what the job's ``stage`` shows while these tasks run.
    """

    kind: str
    tasks: int
    label: str
    after: str | None = None

    def as_json(self) -> dict:
        d: dict[str, Any] = {"kind": self.kind, "tasks": int(self.tasks), "label": self.label}
        if self.after:
            d["after"] = self.after
        return d


FENCE_HEX_DIGITS = 16


def new_fence() -> str:
    """A fence token: 64 random bits as 16 lowercase hex digits (a string everywhere: JSON and JS numbers hold 53 bits)."""
    return secrets.token_hex(FENCE_HEX_DIGITS // 2)
