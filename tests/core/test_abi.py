"""The kernel's data is written once: the generated headers are what core/abi.py gives now."""

from __future__ import annotations

from tireobs_can.core import abi
from tireobs_can.core.types import Health
from tireobs_can.tools import codegen


def test_generated_files_are_current():
    assert codegen.stale() == [], "run python -m tireobs_can.tools.codegen"
    assert codegen.main(["--check"]) == 0


def test_the_headers_carry_every_health_bit_and_struct():
    mcu, host = abi.header(), abi.host_header()
    for bit in Health:
        assert f"FXP_{bit.name} = {bit.value}," in mcu
    for name in abi.STRUCTS:
        assert f"}} {name};" in (mcu if name.startswith("fxp_") else host)
    assert "double" not in mcu  # the MCU's header is integers only
