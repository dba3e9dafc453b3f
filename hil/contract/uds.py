"""The bench's UDS client: udsoncan's Client over can-isotp on a python-can bus, with the
DIDs of a diagnostic description (hil.contract.diagnostics) as its codecs. For any ECU on
the bus that speaks UDS on the profile's ids (``diagnostics:``), the reference controller
or a real one (docs/diagnostics.md).

    with UdsTester(bus, profile.diagnostics, description) as t:
        t.client.change_session(3)             # udsoncan's Client
        t.read_did("p_cyl")                    # by the description's name
        t.dtcs(0x08)                           # [(name, number, status)]
"""

from __future__ import annotations

import can
import isotp
import udsoncan
import udsoncan.configs
from udsoncan.client import Client
from udsoncan.connections import PythonIsoTpConnection
from udsoncan.exceptions import (InvalidResponseException, NegativeResponseException,
                                 TimeoutException, UnexpectedResponseException)

from hil.contract.diagnostics import Description, Did
from hil.errors import HilError

# the status bits (ISO 14229-1 D.2), for the names a tester prints
STATUS_NAMES = ("testFailed", "testFailedThisOperationCycle", "pendingDTC", "confirmedDTC",
                "testNotCompletedSinceLastClear", "testFailedSinceLastClear",
                "testNotCompletedThisOperationCycle", "warningIndicatorRequested")


def status_names(status: int) -> list[str]:
    return [n for i, n in enumerate(STATUS_NAMES) if status & (1 << i)]


class _Codec(udsoncan.DidCodec):
    def __init__(self, did: Did):
        super().__init__()
        self.did = did

    def encode(self, *value) -> bytes:
        return self.did.encode(value[0])

    def decode(self, data: bytes):
        return self.did.decode(bytes(data))

    def __len__(self) -> int:
        return self.did.length


def client_config(description: Description, timeout_s: float = 2.0) -> dict:
    """udsoncan's client configuration with the description's DIDs. The tester keeps its
    own P2 (``timeout_s``) instead of the server's 50 ms: it runs on a shared machine."""
    cfg = dict(udsoncan.configs.default_client_config)
    cfg["data_identifiers"] = {d.id: _Codec(d) for d in description.dids.values()}
    cfg.update(use_server_timing=False, p2_timeout=timeout_s, request_timeout=3 * timeout_s,
               p2_star_timeout=max(timeout_s, description.p2_star_s))
    return cfg


def isotp_params(stmin_s: float = 0.0, block_size: int = 0, blocking_send: bool = True) -> dict:
    """can-isotp parameters of both ends (the tester, the ECU stand-in's server): frames
    padded to 8 bytes with 0xCC, STmin and block size of the flow control this end sends
    when it receives a multi-frame message."""
    return {"stmin": int(round(stmin_s * 1e3)), "blocksize": int(block_size),
            "tx_data_min_length": 8, "tx_padding": 0xCC, "max_frame_size": 4095,
            "rx_flowcontrol_timeout": 1000, "rx_consecutive_frame_timeout": 1000,
            "blocking_send": blocking_send}


class UdsTester:
    """A tester on ``bus`` (python-can) for the ids of ``section`` (the profile's
    ``diagnostics:``): ``client`` is udsoncan's Client, open while the tester is."""

    def __init__(self, bus: can.BusABC, section, description: Description, *,
                 stmin_s: float = 0.0, block_size: int = 0, timeout_s: float = 2.0):
        self.bus = bus
        self.description = description
        # only the ECU's answers reach the stack (in the kernel on socketcan)
        bus.set_filters([{"can_id": section.response_id, "can_mask": 0x7FF, "extended": False}])
        self.notifier = can.Notifier(bus, [], timeout=0.05)
        addr = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=section.request_id,
                             rxid=section.response_id)
        self.stack = isotp.NotifierBasedCanStack(bus, self.notifier, address=addr,
                                                 params=isotp_params(stmin_s, block_size))
        self.conn = PythonIsoTpConnection(self.stack)
        self.client = Client(self.conn, config=client_config(description, timeout_s))
        self._open = False

    def open(self) -> "UdsTester":
        self.client.open()
        self._open = True
        return self

    def close(self) -> None:
        if self._open:
            self._open = False
            self.client.close()
        self.notifier.stop()

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()

    def read_did(self, name: str):
        did = self.description.did(name)
        return self.client.read_data_by_identifier_first(did.id)

    def dtcs(self, mask: int = 0xFF) -> list[tuple[str, int, int]]:
        """``[(name, number, status)]`` of the DTCs whose status has a bit of ``mask``."""
        r = self.client.get_dtc_by_status_mask(mask)
        return [(self.description.dtc_name(d.id), d.id, d.status.get_byte_as_int())
                for d in r.service_data.dtcs]


def uds_error(e: Exception, what: str) -> HilError:
    """One line for a failed UDS exchange."""
    if isinstance(e, NegativeResponseException):
        r = e.response
        return HilError(f"{what}: negative response 0x{r.code:02X} ({r.code_name})")
    if isinstance(e, TimeoutException):
        return HilError(f"{what}: no answer from the ECU ({e})")
    if isinstance(e, (InvalidResponseException, UnexpectedResponseException)):
        return HilError(f"{what}: the ECU's answer is malformed ({e})")
    return HilError(f"{what}: {e}")
