"""The queue's Lua scripts: ``lua/<name>.lua``, each run after the shared ``lua/prelude.lua``.

Every change to the queue's state is one of these scripts, so that it is atomic
and reports itself (an event on the job's stream) in the same step. Every script
gets the key prefix as ``ARGV[1]``; the prelude (then ``lua/job_gates.lua``, ``lua/frame_helpers.lua``
and ``lua/photon_frames.lua``) binds it (``P``), reads the Redis clock once (``NOW``, ms) and defines
the helpers the scripts share (key names, state changes, enqueueing, the queue's heartbeat ``touch``).

*All or nothing*: Redis does not undo a script that fails half-way, so every
script checks its inputs (numbers finite, counts whole) before its first
write, and the Python methods check them before calling.

The files are package data (``pyproject.toml``), read once per process;
`Scripts` registers every one on a client (``register_script`` only hashes the
source: the script is sent on its first call, and again after a Redis restart).
A new script is a new ``.lua`` file plus its name in `SCRIPT_NAMES` and `Scripts`.
"""

from __future__ import annotations

from functools import cache
from importlib import resources

from redis.commands.core import Script

SCRIPT_NAMES = (
    "submit",
    "enqueue",
    "cleanup",
    "claim",
    "renew",
    "complete",
    "complete_batch",
    "fail",
    "release",
    "cancel",
    "retry",
    "delete",
    "recover",
    "lost_records",
    "finish",
    "reopen",
    "abort",
    "heartbeat",
    "now",
    "owned_count",
    "own",
    "index_owners",
    "job_control",
    "worker_control",
    "frame_done",
    "retry_frame",
    "refine",
)


PRELUDES = ("prelude", "job_gates", "frame_helpers", "photon_frames")
"""The files every script starts with, in order (shared helpers, the job gates, a sequence's frames, a photon
sequence's per-frame gate; no script of their own)."""

INCLUDES = {"complete": ("task_completion",), "complete_batch": ("task_completion",)}
"""Helper files some scripts share, after the preludes (one task's completion: `complete` and `complete_batch`)."""


@cache
def lua_file(name: str) -> str:
    """The text of ``lua/<name>.lua``."""
    return resources.files(__package__).joinpath("lua", f"{name}.lua").read_text(encoding="utf-8")


def source(name: str) -> str:
    """The full source of script ``name``: the preludes, its `INCLUDES`, then its own file."""
    if name not in SCRIPT_NAMES:
        raise ValueError(f"unknown script {name!r}")
    return "\n".join([*(lua_file(p) for p in (*PRELUDES, *INCLUDES.get(name, ()))), lua_file(name)])


class Scripts:
    """Every script of `SCRIPT_NAMES`, registered on one client; call one as ``scripts.claim(args=[prefix, ...])``."""

    submit: Script
    enqueue: Script
    cleanup: Script
    claim: Script
    renew: Script
    complete: Script
    complete_batch: Script
    fail: Script
    release: Script
    cancel: Script
    retry: Script
    delete: Script
    recover: Script
    lost_records: Script
    finish: Script
    reopen: Script
    abort: Script
    heartbeat: Script
    now: Script
    owned_count: Script
    own: Script
    index_owners: Script
    job_control: Script
    worker_control: Script
    frame_done: Script
    retry_frame: Script
    refine: Script

    def __init__(self, client):
        for name in SCRIPT_NAMES:
            setattr(self, name, client.register_script(source(name)))
