#!/usr/bin/env python3
"""A stand-in for an Uno's bootloader (STK500 v1, what ``avrdude -c arduino`` speaks) on a
pseudo-terminal, so that ``make -C hardware/firmware flash`` can be run dry without a board:
``avrdude -n`` syncs, reads the ATmega328P's signature and parses the hex, writing nothing.

Usage: python hardware/flash/stk500_stub.py   (prints the pty path, serves until killed or
``--count`` sessions have ended)
"""

import argparse
import os
import pty
import select
import sys
import tty

OK, INSYNC, CRC_EOP = 0x10, 0x14, 0x20
SIGNATURE = bytes((0x1E, 0x95, 0x0F))          # ATmega328P
# command byte -> number of argument bytes before CRC_EOP
ARGS = {0x30: 0, 0x31: 0, 0x41: 1, 0x42: 20, 0x45: 5, 0x50: 0, 0x51: 0, 0x55: 2, 0x56: 4, 0x64: None,
        0x74: 3, 0x75: 0}


def answer(cmd: int, args: bytes) -> bytes:
    """The bootloader's reply to one complete command."""
    if cmd == 0x41:                      # get parameter: hardware / software versions
        return bytes((INSYNC, {0x80: 2, 0x81: 4, 0x82: 4}.get(args[0], 3), OK))
    if cmd == 0x75:
        return bytes((INSYNC,)) + SIGNATURE + bytes((OK,))
    if cmd == 0x56:                      # universal (SPI pass-through): a zero byte
        return bytes((INSYNC, 0, OK))
    if cmd == 0x74:                      # read page: an erased page
        size = (args[0] << 8) | args[1]
        return bytes((INSYNC,)) + b"\xff" * size + bytes((OK,))
    return bytes((INSYNC, OK))


def serve(fd: int, once: bool) -> None:
    """Answer STK500 v1 commands on the pty master ``fd``."""
    buf = bytearray()
    while True:
        r, _, _ = select.select([fd], [], [], 1.0)
        if not r:
            continue
        try:
            data = os.read(fd, 256)
        except OSError:                  # the other side closed: a session ended
            if once:
                return
            continue
        buf += data
        while buf:
            cmd = buf[0]
            if cmd not in ARGS:
                del buf[0]
                continue
            n = ARGS[cmd]
            if cmd == 0x64:              # program page: size hi, lo, type, data
                if len(buf) < 4:
                    break
                n = 3 + ((buf[1] << 8) | buf[2])
            if len(buf) < 2 + n:
                break
            args, eop = bytes(buf[1:1 + n]), buf[1 + n]
            del buf[:2 + n]
            os.write(fd, answer(cmd, args) if eop == CRC_EOP else bytes((0x15,)))   # 0x15: no sync


def main() -> int:
    """Open the pty, print its path, serve."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.parse_args()
    master, slave = pty.openpty()
    tty.setraw(slave)
    print(os.ttyname(slave), flush=True)
    try:
        serve(master, once=False)
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
