"""The queue's Lua scripts as package data, and the job and task states spelled out once.

`service.jobs` (`JobState`, `TileState`, `ACTIVE_STATES`, ...) is the source of the
state names; the Lua scripts and the dashboard spell them as string literals, so
these tests fail when a copy names a state the enums do not have, or misses one.
No Redis needed: the scripts are read as text.
"""

from __future__ import annotations

import fnmatch
import re
import tomllib
from pathlib import Path

import pytest

from service.jobs import ACTIVE_STATES, RETRYABLE_STATES, TERMINAL_STATES, JobState, TileState
from service.protocol import scripts
from service.protocol.scripts import SCRIPT_NAMES, Scripts

ROOT = Path(__file__).resolve().parent.parent
LUA = ROOT / "service" / "protocol" / "lua"
JOB = {s.value for s in JobState}
TASK = {s.value for s in TileState}


def all_lua() -> str:
    return "\n".join(p.read_text() for p in sorted(LUA.glob("*.lua")))


def literals(pattern: str, text: str) -> set[str]:
    return set(re.findall(pattern, text))


def test_every_script_has_its_file_and_every_file_is_a_script():
    files = {p.stem for p in LUA.glob("*.lua")}
    included = {f for names in scripts.INCLUDES.values() for f in names}
    assert files == set(SCRIPT_NAMES) | set(scripts.PRELUDES) | included
    assert set(scripts.INCLUDES) <= set(SCRIPT_NAMES)
    assert set(Scripts.__annotations__) == set(SCRIPT_NAMES)
    for name in SCRIPT_NAMES:
        src = scripts.source(name)
        assert src.startswith(scripts.lua_file("prelude")) and src.endswith(scripts.lua_file(name))
    with pytest.raises(ValueError, match="unknown script 'nope'"):
        scripts.source("nope")


def test_lua_files_are_package_data():
    """A non-editable install ships the scripts: the ``service`` package data globs match every file."""
    globs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["service"]
    for p in LUA.glob("*.lua"):
        rel = p.relative_to(ROOT / "service").as_posix()
        assert any(fnmatch.fnmatch(rel, g) for g in globs), rel


def test_scripts_register_on_a_client():
    class Client:
        def __init__(self):
            self.sources: list[str] = []

        def register_script(self, src: str):
            self.sources.append(src)
            return src

    c = Client()
    s = Scripts(c)
    assert c.sources == [scripts.source(n) for n in SCRIPT_NAMES]
    assert s.claim == scripts.source("claim")


def test_no_lua_in_python_sources():
    call = "redis" + ".call"
    offenders = [str(p) for d in ("service", "worker") for p in (ROOT / d).rglob("*.py") if call in p.read_text()]
    assert offenders == []


def test_lua_job_states_are_the_enum():
    lua = all_lua()
    entered = literals(r"set_state\(\w+, '(\w+)'\)", lua)
    assert entered == JOB, "every job state is entered by some script, and no other"
    compared = literals(r"\bstate\s*[=~]=\s*'(\w+)'", lua) | literals(r"'state'\)\s*[=~]=\s*'(\w+)'", lua)
    compared |= literals(r"':jobs:(\w+)'", lua)
    assert compared and compared <= JOB, compared - JOB
    active = re.search(r"local function active\(state\) return (.*) end", lua)
    assert active and literals(r"'(\w+)'", active.group(1)) == {s.value for s in ACTIVE_STATES}


def test_lua_task_states_are_the_enum():
    lua = all_lua()
    entered = literals(r"task_state\([^()]*, '(\w+)'\)", lua)
    assert entered == TASK, "every task state is entered by some script, and no other"
    compared = literals(r"\b(?:s|ts)\s*[=~]=\s*'(\w+)'", lua) | literals(r"'s:' \.\. \w+\)\s*[=~]=\s*'(\w+)'", lua)
    compared |= literals(r"cfield\(\w+, '(\w+)'\)", lua) | literals(r"'n_(\w+)'", lua) | literals(r"\{state = '(\w+)'", lua)
    assert compared and compared <= TASK, compared - TASK
    submit = (LUA / "submit.lua").read_text()
    assert literals(r"'n_(\w+)'", submit) == TASK - {"waiting"}  # submit's zeroed counts: every state a tile starts from


def test_dashboard_states_are_the_enum():
    js = (ROOT / "service" / "api" / "static" / "app.js").read_text()

    def const(name: str) -> list[str]:
        m = re.search(rf"const {name} = (?:new Set\()?\[([^\]]*)\]", js)
        assert m, f"app.js has no {name}"
        return re.findall(r"'(\w+)'", m.group(1))

    assert const("JOB_STATES") == [s.value for s in JobState]
    assert const("TILE_STATES") == [s.value for s in TileState]
    assert set(const("TERMINAL")) == {s.value for s in TERMINAL_STATES}
    assert set(const("ACTIVE")) == {s.value for s in ACTIVE_STATES}
    assert set(const("RETRYABLE")) == {s.value for s in RETRYABLE_STATES}
