"""The C side: the host build of frame_codec.c against the shared vectors (plain gcc), and the
ATmega328P firmware build with Debian's avr-gcc + arduino-core-avr (skipped only if avr-gcc is absent)."""

import os
import shutil
import subprocess

import pytest

from .conftest import HARDWARE_DIR, VECTORS

FIRMWARE_DIR = os.path.join(HARDWARE_DIR, "firmware")
ARDUINO_CORE = "/usr/share/arduino/hardware/arduino/avr/cores/arduino"


def _make(target, build, timeout=300):
    return subprocess.run(["make", "-C", FIRMWARE_DIR, f"BUILD={build}", f"VECTORS={VECTORS}", target],
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None, reason="no make/cc")
def test_c_codec_host_build_passes_shared_vectors(tmp_path):
    result = _make("host-test", tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    last = [ln for ln in result.stdout.splitlines() if ln.endswith("failed")][-1]
    passed, failed = int(last.split()[0]), int(last.split()[2])
    assert failed == 0
    assert passed >= 30, last


@pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None, reason="no make/cc")
def test_c_host_test_detects_a_wrong_vector(tmp_path):
    """The C test really compares: a vector file with one wrong CRC must fail."""
    with open(VECTORS) as fh:
        text = fh.read().replace("crc 313233343536373839 29B1", "crc 313233343536373839 29B2")
    bad = tmp_path / "bad_vectors.txt"
    bad.write_text(text)
    build = tmp_path / "build"
    result = subprocess.run(["make", "-C", FIRMWARE_DIR, f"BUILD={build}", f"VECTORS={bad}", "host-test"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode != 0
    assert "1 failed" in result.stdout


@pytest.mark.skipif(shutil.which("avr-gcc") is None,
                    reason="avr-gcc not installed (apt-get install gcc-avr avr-libc arduino-core-avr)")
def test_firmware_builds_for_atmega328p_and_fits(tmp_path):
    if not os.path.isdir(ARDUINO_CORE):
        pytest.fail(f"avr-gcc is installed but the Arduino core is missing: {ARDUINO_CORE} "
                    "(apt-get install arduino-core-avr)")
    result = _make("firmware", tmp_path)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "warning" not in result.stderr.lower(), result.stderr
    assert (tmp_path / "firmware.hex").stat().st_size > 1000
    size = _make("size", tmp_path)
    assert size.returncode == 0, size.stdout + size.stderr
    assert "flash" in size.stdout


@pytest.mark.skipif(shutil.which("make") is None or shutil.which("c++") is None or shutil.which("cc") is None,
                    reason="no make/cc/c++")
def test_firmware_logic_on_host_mocks(tmp_path):
    """firmware.cpp against host mocks of the Arduino core: 500 Hz samples with the IMU registers,
    saturation to the ENABLE limit, the 100 ms watchdog, IMU fault, non-blocking TX."""
    result = _make("firmware-host-test", tmp_path)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    last = [ln for ln in result.stdout.splitlines() if ln.endswith("failed")][-1]
    assert last.endswith(" 0 failed")
    assert int(last.split()[0]) >= 30, last
