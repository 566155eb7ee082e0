"""What the simulated PLC relies on in pyads's test server, checked one by one: a pyads release
that changes any of it fails here, loudly and by name, instead of making the ADS tests flaky.

The test server's public API (AdsTestServer(handler, ip_address, port, logging), AdvancedHandler
.add_variable, PLCVariable(name, value, ads_type, symbol_type)) is used as documented; these are
the details beyond it (pyads says the test server's support "is not guaranteed"), each with the
reason cableref.plc.simplc needs it."""

from __future__ import annotations

import inspect

import pyads
import pytest
from packaging.version import Version
from pyads.testserver import AdsTestServer, AdvancedHandler
from pyads.testserver.advanced_handler import PLCVariable
from pyads.testserver.handler import AmsHeader, AmsPacket, AmsResponseData

CHANGED = f"pyads {pyads.__version__} changed what the simulated PLC relies on: "


def test_pyads_version_is_in_the_tested_range() -> None:
    # pyproject bounds pyads to the range CI runs; a wider install is untested
    assert Version("3.6") <= Version(pyads.__version__) < Version("3.7"), CHANGED + "version"


def test_variable_write_is_the_hook_for_memory_semantics() -> None:
    # _MemoryVariable overrides write(value, request) so that a short write keeps the tail
    # (a torn mailbox) and reads value back from the instance
    params = list(inspect.signature(PLCVariable.write).parameters)
    assert params[:3] == ["self", "value", "request"], CHANGED + f"PLCVariable.write{params}"
    var = PLCVariable("x", bytes(4), pyads.constants.ADST_VOID, "UDINT")
    assert var.value == bytes(4), CHANGED + "PLCVariable.value"
    var.value = b"\x01\x00\x00\x00"
    assert var.value == b"\x01\x00\x00\x00", CHANGED + "PLCVariable.value is not plain storage"


def test_handler_answers_each_request_through_handle_request() -> None:
    # _Handler wraps handle_request to answer a failure with an ADS error code
    sig = inspect.signature(AdvancedHandler.handle_request)
    assert list(sig.parameters) == ["self", "request"], CHANGED + "AdvancedHandler.handle_request"
    # the error answer is built from the request's header fields
    assert AmsResponseData._fields == ("state_flags", "error_code", "data"), CHANGED + "response"
    assert "ams_header" in AmsPacket._fields, CHANGED + "AmsPacket.ams_header"
    assert {"state_flags", "error_code"} <= set(AmsHeader._fields), CHANGED + "AmsHeader"


@pytest.mark.ads
def test_server_socket_and_request_history() -> None:
    # SimulatedPlc listens on server.server before the thread runs (no refused first connect)
    # and bounds server.request_history (pyads keeps every request otherwise: a memory leak)
    src = inspect.getsource(AdsTestServer.__init__)
    assert "self.server = socket.socket" in src, CHANGED + "AdsTestServer.server"
    assert "self.request_history" in src, CHANGED + "AdsTestServer.request_history"
    params = inspect.signature(AdsTestServer.__init__).parameters
    assert {"handler", "ip_address", "port", "logging"} <= set(params), CHANGED + "AdsTestServer"
