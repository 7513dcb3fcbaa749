"""Phidgets light sensors (1127, 1143, LUX1000) through PyPI ``phidget22`` (docs/architecture.md).

The library's callbacks run on its own thread: they only convert and store the newest reading
under a lock; ``read()`` hands it out, or raises DriverTimeout when it is stale or detached.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

from adacov.drivers.base import DriverTimeout, DriverUnavailable, LightReading, LightSensor

MODELS = ("1127", "1143", "lux1000")

#: phidget22 channel class per model: the analog sensors are voltage inputs, LUX1000 a light sensor
CHANNEL_CLASS = {"1127": "VoltageInput", "1143": "VoltageInput", "lux1000": "LightSensor"}

#: Phidget22.ErrorCode.EPHIDGET_TIMEOUT: openWaitForAttachment found no matching device
_TIMEOUT_CODE = 3

_INSTALL_HINT = "pip install 'adacov[phidgets]'"
_LIBUSB_HINT = "install Debian's libusb-1.0-0 (sudo apt-get install libusb-1.0-0)"


def lux_from_volts(model: str, volts: float) -> float:
    """Lux from the analog sensor's output voltage (Phidgets' product formulas)."""
    if model == "1127":
        return 200.0 * volts  # 1127 Precision Light Sensor: 0-5 V -> 0-1000 lux
    if model == "1143":
        return math.exp(4.77 * volts - 0.56905)  # 1143 (70000 lux): logarithmic response
    raise ValueError(f"model {model!r} has no voltage formula")


def _real_channel(class_name: str) -> Any:
    """Construct a phidget22 channel (raises OSError when libusb is missing)."""
    if class_name == "LightSensor":
        from Phidget22.Devices.LightSensor import LightSensor as PhidgetLightChannel

        return PhidgetLightChannel()
    from Phidget22.Devices.VoltageInput import VoltageInput

    return VoltageInput()


class PhidgetsLight(LightSensor):
    """A Phidgets light sensor: the 1127/1143 on an InterfaceKit or VINT port, or the LUX1000."""

    INJECTED = ("clock", "channel_factory")

    def __init__(
        self,
        *,
        model: str,
        serial_number: int = -1,
        channel: int = 0,
        hub_port: int = -1,
        attach_timeout_s: float = 5.0,
        stale_after_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        channel_factory: Callable[[str], Any] | None = None,
    ) -> None:
        if model not in MODELS:
            raise ValueError(f"model must be one of {', '.join(MODELS)}, got {model!r}")
        if attach_timeout_s <= 0 or stale_after_s <= 0:
            raise ValueError("attach_timeout_s and stale_after_s must be > 0")
        self.model = model
        self.serial_number = int(serial_number)
        self.channel = int(channel)
        self.hub_port = int(hub_port)
        self.attach_timeout_s = float(attach_timeout_s)
        self.stale_after_s = float(stale_after_s)
        self._clock = clock
        self._factory = channel_factory
        self._ch: Any = None
        self._lock = threading.Lock()
        self._latest: LightReading | None = None
        self._attached = False
        self._sensor_types: dict[str, int] = {}
        #: library errors reported through the error handler, and readings dropped as invalid
        self.errors = 0
        self.rejected = 0

    # -- life cycle -------------------------------------------------------------------------

    def open(self) -> None:
        if self._is_open:
            return
        try:
            from Phidget22.PhidgetException import PhidgetException
            from Phidget22.VoltageSensorType import VoltageSensorType
        except ImportError as exc:
            raise DriverUnavailable(
                f"the phidgets driver needs the phidget22 package: {_INSTALL_HINT} ({exc})"
            ) from exc
        self._sensor_types = {
            "1127": VoltageSensorType.SENSOR_TYPE_1127,
            "1143": VoltageSensorType.SENSOR_TYPE_1143,
        }
        factory = self._factory or _real_channel
        try:
            ch = factory(CHANNEL_CLASS[self.model])
        except OSError as exc:
            raise DriverUnavailable(
                f"phidget22 cannot load its native library: {_LIBUSB_HINT} ({exc})"
            ) from exc
        try:
            self._address(ch)
            ch.setOnAttachHandler(self._on_attach)
            ch.setOnDetachHandler(self._on_detach)
            ch.setOnErrorHandler(self._on_error)
            if self.model == "lux1000":
                ch.setOnIlluminanceChangeHandler(self._on_illuminance)
            else:
                ch.setOnVoltageChangeHandler(self._on_voltage)
                ch.setOnSensorChangeHandler(self._on_sensor)
            ch.openWaitForAttachment(max(1, round(self.attach_timeout_s * 1000)))
        except PhidgetException as exc:  # a bad address or no device: typed, channel released
            self._safe_close(ch)
            raise self._open_error(exc) from exc
        self._ch = ch
        self._is_open = True

    def close(self) -> None:
        ch, self._ch = self._ch, None
        self._is_open = False
        with self._lock:
            self._attached = False
        if ch is not None:
            self._safe_close(ch)

    def read(self) -> LightReading:
        if not self._is_open:
            raise DriverTimeout("light sensor is not open")
        now = self._clock()
        with self._lock:
            latest, attached = self._latest, self._attached
        if not attached:
            raise DriverTimeout(f"light sensor {self._where()} is detached (plug it back in)")
        if latest is None or now - latest.stamp_s > self.stale_after_s:
            age = "no reading yet"
            if latest is not None:
                age = f"newest is {now - latest.stamp_s:.2f} s old"
            raise DriverTimeout(f"light sensor {self._where()} is stale ({age})")
        return latest

    @property
    def attached(self) -> bool:
        with self._lock:
            return self._attached

    # -- helpers ----------------------------------------------------------------------------

    def _address(self, ch: Any) -> None:
        ch.setDeviceSerialNumber(self.serial_number)
        ch.setChannel(self.channel)
        if self.hub_port >= 0:
            ch.setHubPort(self.hub_port)
            if self.model != "lux1000":
                # an analog sensor plugged straight into a VINT port: the port is the device
                ch.setIsHubPortDevice(True)

    def _open_error(self, exc: Any) -> Exception:
        detail = getattr(exc, "details", "") or getattr(exc, "description", "") or str(exc)
        detail = " ".join(str(detail).split())  # the library's details span several lines
        if getattr(exc, "code", None) == _TIMEOUT_CODE:
            return DriverTimeout(
                f"no Phidgets light sensor {self._where()} attached within "
                f"{self.attach_timeout_s:g} s: plug in the sensor and check the serial number, "
                f"channel and hub port ({detail})"
            )
        return DriverUnavailable(f"cannot open light sensor {self._where()}: {detail}")

    def _where(self) -> str:
        serial = "any serial" if self.serial_number < 0 else f"serial {self.serial_number}"
        port = "" if self.hub_port < 0 else f", hub port {self.hub_port}"
        return f"{self.model} ({serial}, channel {self.channel}{port})"

    @staticmethod
    def _safe_close(ch: Any) -> None:
        try:
            ch.close()
        except Exception:  # closing a half-open channel must never mask the real error
            return

    def _store(self, lux: float) -> None:
        if not math.isfinite(lux) or lux < 0:
            self.rejected += 1
            return
        reading = LightReading(stamp_s=self._clock(), lux=float(lux))
        with self._lock:
            self._latest = reading

    # -- phidget22 callbacks (library thread) -----------------------------------------------

    def _on_attach(self, ch: Any) -> None:
        # settings made after attach, or the library resets them; a change trigger of 0 makes
        # the channel report every data interval, so constant light never looks stale
        if self.model == "lux1000":
            self._try(ch.setIlluminanceChangeTrigger, 0.0)
        else:
            self._try(ch.setSensorType, self._sensor_types[self.model])
            self._try(ch.setVoltageChangeTrigger, 0.0)
            self._try(ch.setSensorValueChangeTrigger, 0.0)
        with self._lock:
            self._attached = True

    def _try(self, setter: Callable[[Any], None], value: Any) -> None:
        try:
            setter(value)
        except Exception:  # a callback must never raise into the library's thread
            self.errors += 1

    def _on_detach(self, ch: Any) -> None:
        with self._lock:
            self._attached = False
            self._latest = None

    def _on_error(self, ch: Any, code: Any, description: str) -> None:
        self.errors += 1

    def _on_voltage(self, ch: Any, volts: float) -> None:
        self._store(lux_from_volts(self.model, volts))

    def _on_sensor(self, ch: Any, value: float, unit: Any) -> None:
        # with a sensor type set the library sends SensorChange instead of VoltageChange;
        # convert the voltage ourselves so every model uses one formula
        try:
            volts = float(ch.getVoltage())
        except Exception:
            self.rejected += 1
            return
        self._store(lux_from_volts(self.model, volts))

    def _on_illuminance(self, ch: Any, lux: float) -> None:
        self._store(lux)
