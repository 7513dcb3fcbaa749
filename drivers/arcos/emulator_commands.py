"""What the emulated P3-AT does with each ARCOS command once open (docs/arcos.md §5, §7, §11.6).

ARCOS acknowledges nothing: commands only change the robot's state; CONFIG and ENCODER requests
produce packets. Integer arguments arrive already signed (0x1B = negative, docs/arcos.md §2.4).
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from collections.abc import Callable

from adacov.drivers.arcos import protocol as p
from adacov.drivers.arcos.emulator_motion import Motion

C = p.Cmd
TICKS_MM = 128  # encoder ticks per mm reported in CONFIG and used for ENCODER packets
_IGNORED = frozenset(
    (C.POLLING, C.SAY, C.JOYINFO, C.SETRVDIR, C.DCHEAD, C.DIGOUT, C.IOREQUEST, C.HOSTBAUD,
     C.GYRO, C.BATTERYINFO, C.JOYDRIVE, C.REVCOUNT, C.DRIFTFACTOR, C.TICKSMM, C.SOUNDTOG,
     C.POWERONLIKE_RESET, 255)
)  # fmt: skip
_ESTOP_ALIAS = 57  # AMRISim also treats 57 as an emergency stop (docs/arcos.md §5, ESTOP row)


class CommandHandlers:
    """Mixin of ArcosEmulator: the per-command behaviour and the CONFIG reply."""

    motion: Motion
    stats: Counter[str]
    conv: p.ConvFactors
    identity: tuple[str, str, str]
    serial_number: str
    sip_period_s: float
    watchdog_s: float
    battery_v: float
    sonar_on: bool
    encoder_mode: int
    bumpstall: int = 0

    _emit: Callable[[bytes, float], None]
    close_session: Callable[[float], None]
    set_odometry: Callable[..., None]

    def dispatch(self, cmd: int, arg: p.CommandArg, now: float) -> None:
        """Act on one command of an open session; unknown or malformed ones are only counted."""
        if cmd in (C.PULSE, C.OPEN):
            return  # PULSE keeps the watchdog fed; a repeated OPEN changes nothing
        if cmd == C.CLOSE:
            self.close_session(now)
        elif cmd == C.STOP:
            self.motion.stop()
        elif cmd in (C.ESTOP, _ESTOP_ALIAS):
            self.motion.estop()
        elif cmd == C.SETO:
            self._seto(arg)
        elif cmd == C.CONFIG:
            self._emit(p.encode_config(self.config()), now)
        elif cmd in _IGNORED:
            # HOSTBAUD means nothing on a pty or TCP; 253/255 must never abort (AMRISim does)
            self.stats[f"ignored_{int(cmd)}"] += 1
        elif isinstance(arg, int):
            self._int_command(cmd, arg)
        else:
            self.stats["malformed"] += 1

    def _int_command(self, cmd: int, arg: int) -> None:
        m, lim = self.motion, self.motion.limits
        if cmd == C.ENABLE:
            m.set_enabled(arg != 0)
        elif cmd == C.VEL:
            self._motion(m.set_velocity(arg / 1000.0))
        elif cmd in (C.RVEL, C.ROTATE):
            self._motion(m.set_rotation(math.radians(arg)))
        elif cmd == C.VEL2:
            left, right = p.decode_vel2(arg)
            unit = self.conv.vel2_divisor / 1000.0
            self._motion(m.set_wheels(left * unit, right * unit))
        elif cmd == C.MOVE:
            self._motion(m.move(arg / 1000.0))
        elif cmd == C.HEAD:
            self._motion(m.head(math.radians(arg)))
        elif cmd == C.DHEAD:
            self._motion(m.head(m.heading_rad + math.radians(arg)))
        elif cmd == C.SETV:
            lim.v_max_m_s = min(abs(arg) / 1000.0, lim.v_top_m_s)
            m.v_target = max(-lim.v_max_m_s, min(lim.v_max_m_s, m.v_target))
        elif cmd == C.SETRV:
            lim.omega_max_rad_s = min(math.radians(abs(arg)), lim.omega_top_rad_s)
            m.omega_target = max(-lim.omega_max_rad_s, min(lim.omega_max_rad_s, m.omega_target))
        elif cmd == C.SETA and arg != 0:
            rate = min(abs(arg) / 1000.0, lim.accel_top_m_s2)
            if arg > 0:
                lim.accel_m_s2 = rate
            else:
                lim.decel_m_s2 = rate
        elif cmd == C.SETRA and arg != 0:
            rate = min(math.radians(abs(arg)), lim.alpha_top_rad_s2)
            if arg > 0:
                lim.alpha_rad_s2 = rate
            else:
                lim.alpha_decel_rad_s2 = rate
        elif cmd == C.SONAR:
            self.sonar_on = arg != 0
        elif cmd == C.ENCODER:
            self.encoder_mode = arg if arg in (0, 1, 2) else 0
        elif cmd == C.BUMPSTALL:
            self.bumpstall = arg
        elif cmd == C.BATTEST:
            self.battery_v = 13.0 if arg == 0 else arg / 10.0  # AMRISim: decivolts, 0 = default
        else:
            self.stats[f"unknown_{cmd}"] += 1

    def _motion(self, accepted: bool) -> None:
        if not accepted:
            # motors disabled or an ESTOP still braking (docs/arcos.md §5: ignored until stopped)
            self.stats["motion_ignored"] += 1

    def _seto(self, arg: p.CommandArg) -> None:
        """SETO: odometry to 0, or to AMRISim's optional (x mm, y mm, th deg) int16 triple."""
        if isinstance(arg, bytes) and len(arg) == 7 and arg[0] == p.ARG_INT:
            x_mm, y_mm, th_deg = struct.unpack("<hhh", arg[1:])
            self.set_odometry(x_mm / 1000.0, y_mm / 1000.0, math.radians(th_deg))
        else:
            self.set_odometry()

    def config(self) -> p.ArcosConfig:
        """The CONFIG reply: the current limits in ARCOS units (docs/arcos.md §7).

        Autobaud (``reset_baud``) is 0: HOSTBAUD changes nothing on a pty or TCP, so ARIA must
        never try to switch speed; HostBaud 0 = 9600.
        """
        lim = self.motion.limits
        name, robot_class, subclass = self.identity
        return p.ArcosConfig(
            robot_class=robot_class,
            subclass=subclass,
            serial_number=self.serial_number,
            rot_vel_top=round(math.degrees(lim.omega_top_rad_s)),
            trans_vel_top=round(lim.v_top_m_s * 1000.0),
            rot_accel_top=round(math.degrees(lim.alpha_top_rad_s2)),
            trans_accel_top=round(lim.accel_top_m_s2 * 1000.0),
            pwm_max=400,
            name=name,
            sip_cycle=round(self.sip_period_s * 1000.0),
            host_baud=0,
            front_sonar=1,
            rear_sonar=1,
            low_battery=110,
            watchdog=round(self.watchdog_s * 1000.0),
            rot_vel_max=round(math.degrees(lim.omega_max_rad_s)),
            trans_vel_max=round(lim.v_max_m_s * 1000.0),
            rot_accel=round(math.degrees(lim.alpha_rad_s2)),
            rot_decel=round(math.degrees(lim.alpha_decel_rad_s2)),
            trans_accel=round(lim.accel_m_s2 * 1000.0),
            trans_decel=round(lim.decel_m_s2 * 1000.0),
            reset_baud=0,
            ticks_mm=TICKS_MM,
            firmware_version="adacov-emu 1",
        )
