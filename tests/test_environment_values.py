"""The settings' environment source (service/environment_values.py).

Settings read ``CLFARM_*`` through pydantic-settings before; `environment_values` is that source
without the import. Where pydantic-settings is installed (the test extras), a BaseSettings class of
the same fields is the reference: every case below must give the same values or fail alike.
"""

from __future__ import annotations

import json
import os

import pytest
from pydantic import ValidationError, create_model

from service.environment_values import environment_values
from service.scene.limits import Limits
from service.settings import Settings

CASES = [
    {},
    {"CLFARM_PORT": "9000"},
    {"clfarm_port": "9001"},  # (names are case-insensitive)
    {"CLFARM_PORT": ""},  # (an empty text is a value: an int field refuses it)
    {"CLFARM_PORT": " 80 "},
    {"CLFARM_URL": ""},
    {"CLFARM_URL": "http://farm:8000"},
    {"CLFARM_URL": "ftp://farm"},
    {"CLFARM_ACCESS_LOG": "no"},
    {"CLFARM_ACCESS_LOG": "maybe"},
    {"CLFARM_SHARE_PREPARED": "0"},
    {"CLFARM_LEASE_SECONDS": "1e3"},
    {"CLFARM_WORKERS": "2.0"},
    {"CLFARM_WORKERS": "2.5"},
    {"CLFARM_DATA": "/tmp/farm-data"},
    {"CLFARM_TOKENS_FILE": ""},
    {"CLFARM_LOG_LEVEL": "debug"},
    {"CLFARM_LOG_LEVEL": "loud"},
    {"CLFARM_NO_SUCH_SETTING": "1"},
    {"CLFARM_LIMITS": '{"max_spp": 5}'},
    {"CLFARM_LIMITS": '{"max_spp": -1}'},
    {"CLFARM_LIMITS": "[1]"},
    {"CLFARM_REDIS_URL": "redis://h:1/0", "CLFARM_REDIS_PASSWORD": "p w"},
    {"CLFARM_LIMIT_MAX_SPP": "7", "CLFARM_LIMITS": '{"max_spp": 5, "max_depth": 9}'},
]


def _clear_settings_environment(monkeypatch, env: dict[str, str]) -> None:
    for name in [n for n in os.environ if n.upper().startswith("CLFARM_")]:
        monkeypatch.delenv(name)
    for name, value in env.items():
        monkeypatch.setenv(name, value)


def _read(source) -> tuple[str, object]:
    try:
        return "read", source()
    except ValueError:  # (pydantic-settings' SettingsError is one)
        return "refused", None


@pytest.mark.parametrize("env", CASES, ids=lambda e: json.dumps(e))
def test_the_settings_read_the_environment_as_pydantic_settings_did(monkeypatch, env):
    """The values handed to validation are pydantic-settings' environment source's, case by case
    (validation, the validators and Settings.__init__ are then the same code as before)."""
    pydantic_settings = pytest.importorskip("pydantic_settings")

    class Configured(pydantic_settings.BaseSettings):  # (Settings' configuration when it was a BaseSettings)
        model_config = pydantic_settings.SettingsConfigDict(env_prefix="CLFARM_", extra="ignore")

    fields = {name: (field.annotation, field) for name, field in Settings.model_fields.items()}
    reference_class = create_model("Reference", __base__=Configured, **fields)  # type: ignore[call-overload]
    _clear_settings_environment(monkeypatch, env)
    ours = _read(lambda: environment_values(Settings.model_fields, "CLFARM_"))
    reference = _read(pydantic_settings.EnvSettingsSource(reference_class))
    assert ours == reference


def test_settings_validate_what_the_environment_gives(monkeypatch):
    _clear_settings_environment(monkeypatch, {"clfarm_port": "9001", "CLFARM_ACCESS_LOG": "no", "CLFARM_LIMITS": '{"max_spp": 5}'})
    s = Settings()
    assert (s.port, s.access_log, s.limits.max_spp) == (9001, False, 5)
    _clear_settings_environment(monkeypatch, {"CLFARM_PORT": ""})
    with pytest.raises(ValidationError, match="port"):
        Settings()


def test_names_are_case_insensitive_and_a_model_field_takes_json():
    fields = Settings.model_fields
    values = environment_values(fields, "CLFARM_", {"clfarm_Port": "1", "CLFARM_LIMITS": '{"max_spp": 3}', "OTHER": "x"})
    assert values == {"port": "1", "limits": {"max_spp": 3}}


def test_a_model_field_that_is_no_json_names_its_variable():
    with pytest.raises(ValueError, match=r"CLFARM_LIMITS: '\{max_spp' is not JSON"):
        environment_values(Settings.model_fields, "CLFARM_", {"CLFARM_LIMITS": "{max_spp"})


def test_keyword_arguments_win_over_the_environment(monkeypatch):
    _clear_settings_environment(monkeypatch, {"CLFARM_URL": "http://env:1", "CLFARM_PORT": "9000"})
    s = Settings(url="http://flag:2")
    assert (s.url, s.port) == ("http://flag:2", 9000)
    assert Settings(limits=Limits(max_spp=4)).limits.max_spp == 4
