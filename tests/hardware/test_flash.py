"""Flashing (issue item 7): ``make flash`` names and uses avrdude (installed by ``.ci/run``), at the
bootloader's baud rate (FLASH_BAUD=57600 for the old one); run dry (avrdude -n) against
hardware/flash/stk500_stub.py, an STK500 v1 bootloader on a pty: sync, the ATmega328P signature,
the hex parsed, nothing written."""

import os
import shutil
import subprocess
import sys

import pytest

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
FIRMWARE = os.path.join(REPO, "hardware", "firmware")


def test_ci_installs_avrdude():
    assert " avrdude " in open(os.path.join(REPO, ".ci", "run")).read()


@pytest.mark.skipif(shutil.which("avrdude") is None or shutil.which("avr-gcc") is None,
                    reason="needs avrdude and gcc-avr (.ci/run installs both)")
@pytest.mark.parametrize("baud", ["115200", "57600"])
def test_a_dry_make_flash_talks_to_a_bootloader(tmp_path, baud):
    stub = subprocess.Popen([sys.executable, os.path.join(REPO, "hardware", "flash", "stk500_stub.py")],
                            stdout=subprocess.PIPE, text=True)
    try:
        port = stub.stdout.readline().strip()
        result = subprocess.run(["make", "-C", FIRMWARE, f"BUILD={tmp_path}", "flash", f"PORT={port}",
                                 f"FLASH_BAUD={baud}", "AVRDUDE_FLAGS=-n"], capture_output=True, text=True, timeout=600)
    finally:
        stub.kill()
        stub.wait()
    text = result.stdout + result.stderr
    assert result.returncode == 0, text[-3000:]
    assert f"avrdude -n -p atmega328p -c arduino -P {port} -b {baud}" in text
    assert "bytes of flash verified" in text
    assert "device signature = 0x1e950f (probably m328p)" in text     # avrdude checks it against -p atmega328p
