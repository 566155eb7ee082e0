"""AdsSettings: every invalid field is a ConfigError naming it; the cell's [ads] table is one;
making an AdsController does no I/O (open(), ``with`` or ``connect`` does). No ADS port."""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

import pytest

import cableref as cr
from cableref.base.errors import ConfigError, InputError
from cableref.plc import AdsController, AdsSettings
from cableref.plc.ads import link as link_module
from cableref.plc.ads.settings import CELL_KEYS, TIMEOUT_MAX_S


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("ams_net_id", "1.2.3", r"ads\.ams_net_id: six numbers with dots"),
        ("ams_net_id", 5, r"ads\.ams_net_id: must be a string"),
        ("local_ams_net_id", "192.168.0.10", r"ads\.local_ams_net_id: six numbers"),
        ("ip_address", 127, r"ads\.ip_address: must be a string"),
        ("ip_address", "", r"ads\.ip_address: must not be empty"),
        ("ams_port", 0, r"ads\.ams_port: must be an integer in 1\.\.65535"),
        ("ams_port", 70000, r"ads\.ams_port: must be an integer in 1\.\.65535"),
        ("ams_port", True, r"ads\.ams_port: must be an integer"),
        ("ams_port", "851", r"ads\.ams_port: must be an integer"),
        ("mode", "joints", r"ads\.mode: must be one of pose, cables, got 'joints'"),
        ("timeout_s", 0, r"ads\.timeout_s: must be > 0"),
        ("timeout_s", "x", r"ads\.timeout_s: must be a finite number"),
        ("timeout_s", TIMEOUT_MAX_S + 1, r"ads\.timeout_s: must be <= 600"),
        ("ads_timeout_s", -0.5, r"ads\.ads_timeout_s: must be > 0"),
        ("heartbeat_period_s", float("nan"), r"ads\.heartbeat_period_s: must be a finite"),
        ("plc_watchdog_s", 0.0, r"ads\.plc_watchdog_s: must be > 0"),
        ("reconnect_window_s", -1.0, r"ads\.reconnect_window_s: must be >= 0"),
        ("pose_tolerance", float("inf"), r"ads\.pose_tolerance: must be a finite"),
    ],
)
def test_invalid_field_is_a_config_error_naming_it(field: str, value: Any, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        AdsSettings(**{field: value})
    with pytest.raises(ConfigError, match=message):
        AdsSettings().replace(**{field: value})


def test_defaults_written_once_and_checked() -> None:
    s = AdsSettings()
    assert (s.ams_net_id, s.ams_port, s.mode, s.timeout_s) == ("127.0.0.1.1.1", 851, "pose", 2.0)
    assert s.ip == "127.0.0.1"  # the first four parts of the net id
    assert AdsSettings(ams_net_id="10.0.0.5.1.1").ip == "10.0.0.5"
    assert AdsSettings(ip_address="192.168.1.2").ip == "192.168.1.2"
    assert isinstance(AdsSettings(timeout_s=3).timeout_s, float)
    assert inspect.signature(AdsSettings).parameters["timeout_s"].default == 2.0
    with pytest.raises(AttributeError):
        s.mode = "cables"  # type: ignore[misc]


def test_table_rejects_unknown_keys_and_round_trips() -> None:
    with pytest.raises(ConfigError, match=r"ads\.ams_prt: unknown key \(allowed: "):
        AdsSettings.from_table({"ams_prt": 851})
    with pytest.raises(ConfigError, match=r"ads\.reconnect_window_s: unknown key"):
        AdsSettings.from_table({"reconnect_window_s": 1.0})  # not a key of a cell file
    with pytest.raises(ConfigError, match=r"^ads: must be a table"):
        AdsSettings.from_table([1, 2])
    with pytest.raises(ConfigError, match=r"ads\.nope: unknown key"):
        AdsSettings().replace(nope=1)
    table = {"ams_net_id": "192.168.0.7.1.1", "ams_port": 852, "mode": "cables"}
    s = AdsSettings.from_table(table)
    assert s.table() == {**table, "timeout_s": 2.0}
    assert set(s.table()) <= set(CELL_KEYS)
    assert AdsSettings.from_table(s.table()) == s


def test_cell_ads_table_is_settings(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from cableref.app.cell import default_cell, load_cell

    shipped = default_cell("homing")
    robot = (shipped.parent / "../robots/ipanema3.toml").resolve()
    text = shipped.read_text(encoding="utf-8")
    assert text.count('robot = "../robots/ipanema3.toml"') == 1
    text = text.replace('robot = "../robots/ipanema3.toml"', f"robot = {str(robot)!r}")
    cell = tmp_path / "cell.toml"
    cell.write_text(
        text + '\n[ads]\nams_net_id = "192.168.0.9.1.1"\nmode = "cables"\ntimeout_s = 4\n',
        encoding="utf-8",
    )
    monkeypatch.chdir(tmp_path)
    cfg = load_cell(cell)
    assert cfg.ads == AdsSettings(ams_net_id="192.168.0.9.1.1", mode="cables", timeout_s=4.0)


class _NoConnection:
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        raise AssertionError("pyads.Connection made: the constructor did I/O")


def test_constructing_the_controller_does_not_connect(
    ipanema: cr.Robot, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(link_module.pyads, "Connection", _NoConnection)
    settings = AdsSettings(ams_net_id="127.0.0.2.1.1", mode="cables", timeout_s=0.2)
    ctrl = AdsController(ipanema, settings, client_name="idle pc")
    assert ctrl.settings is settings and ctrl.mode == "cables"
    assert ctrl.address == "127.0.0.2 (AMS 127.0.0.2.1.1:851)"
    ctrl.close()  # closing one never opened does nothing either
    with pytest.raises(AssertionError, match="the constructor did I/O"):
        ctrl.open()  # open() is where the connection is made
    with pytest.raises(AssertionError, match="the constructor did I/O"):
        with ctrl:
            pass


def test_controller_checks_its_arguments_without_io(ipanema: cr.Robot) -> None:
    with pytest.raises(InputError, match="settings: expected AdsSettings"):
        AdsController(ipanema, {"ams_port": 851})  # type: ignore[arg-type]
    with pytest.raises(InputError, match="client_name: 1 to 32 ASCII"):
        AdsController(ipanema, client_name="x" * 33)
    with pytest.raises(ConfigError, match=r"ads\.timeout_s: must be > 0"):
        AdsController.connect(ipanema, timeout_s=-1.0)
