"""The action to the chassis controller (the paper's STM32) as a framed serial command.

Host to controller, 6 bytes per action:

====  =========================================================================
byte  meaning
====  =========================================================================
0     start byte ``0xAA``
1     command: ``0x00`` stay, ``0x01`` move left, ``0x02`` move right
2-3   speed, ``u16`` little-endian, in thousandths of Eq. 21's unit
      (``round(1000 v)``, clipped to 0..65535; 2.0 is ``0x07D0``)
4     sequence number, ``u8``, +1 per frame (wraps)
5     checksum: the sum of bytes 1-4 modulo 256
====  =========================================================================

Controller to host, 3 bytes per frame received intact: ``0x55``, the frame's sequence
number, and their sum modulo 256. The host waits ``timeout_s`` (default 0.1 s) for it. A
port that cannot be opened, a controller that stays silent and an acknowledgement that
does not match raise :class:`~snncompiler.errors.ChassisError` (``snnc run`` exits 2): the
loop never waits forever for a chassis.
"""

from __future__ import annotations

import time

from snncompiler.errors import ChassisError

START, ACK = 0xAA, 0x55
COMMANDS = {"stay": 0x00, "left": 0x01, "right": 0x02}
FRAME_BYTES, ACK_BYTES = 6, 3


def checksum(data: bytes) -> int:
    """The sum of ``data`` modulo 256."""
    return sum(data) & 0xFF


def encode_command(direction: str, speed: float, sequence: int) -> bytes:
    """The 6-byte frame of one action (module docstring)."""
    thousandths = min(max(int(round(1000 * speed)), 0), 0xFFFF)
    body = bytes([COMMANDS[direction], thousandths & 0xFF, thousandths >> 8, sequence & 0xFF])
    return bytes([START]) + body + bytes([checksum(body)])


def encode_ack(sequence: int) -> bytes:
    """The controller's 3-byte acknowledgement of frame ``sequence``."""
    return bytes([ACK, sequence & 0xFF, checksum(bytes([ACK, sequence & 0xFF]))])


class ChassisLink:
    """A serial port to the chassis controller (pyserial), one acknowledged frame per action.

    Parameters
    ----------
    port
        The device (``/dev/ttyUSB0``, ``/dev/ttyACM0``, a pseudo-terminal in tests).
    baudrate, timeout_s
        Line speed, and how long to wait for an acknowledgement (and for a write).
    """

    def __init__(self, port: str, baudrate: int = 115_200, timeout_s: float = 0.1):
        import serial

        self.port, self.timeout_s = port, timeout_s
        try:
            self.serial = serial.Serial(port, baudrate, timeout=timeout_s,
                                        write_timeout=timeout_s)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise ChassisError(f"cannot open the chassis controller's serial port {port} ({exc})",
                               ["check the cable and the device name (ls /dev/ttyUSB* /dev/ttyACM*)",
                                "and that no other program holds the port"]) from None
        self.sequence = 0

    def send(self, direction: str, speed: float) -> float:
        """Send one action and wait for its acknowledgement; returns the round trip in ms."""
        import serial

        frame = encode_command(direction, speed, self.sequence)
        started = time.perf_counter()
        try:
            self.serial.reset_input_buffer()
            self.serial.write(frame)
            self.serial.flush()
            reply = self.serial.read(ACK_BYTES)
        except (serial.SerialException, OSError) as exc:
            raise ChassisError(f"the serial port {self.port} failed while sending an action "
                               f"({exc})", ["check the cable; the controller may have reset"]) from None
        if len(reply) < ACK_BYTES:
            raise ChassisError(
                f"the chassis controller on {self.port} did not acknowledge frame "
                f"{self.sequence} within {1000 * self.timeout_s:.0f} ms "
                f"(got {len(reply)} of {ACK_BYTES} bytes)",
                ["check that the controller runs its command firmware and the baud rate matches"])
        if reply != encode_ack(self.sequence):
            raise ChassisError(f"the chassis controller on {self.port} answered {reply.hex()} to "
                               f"frame {self.sequence} (expected {encode_ack(self.sequence).hex()})",
                               ["check the baud rate and the frame format in the README"])
        self.sequence = (self.sequence + 1) & 0xFF
        return 1000 * (time.perf_counter() - started)

    def close(self) -> None:
        self.serial.close()
