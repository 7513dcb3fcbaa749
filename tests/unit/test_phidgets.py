"""The phidgets light driver with a fake phidget22 channel, and the real library with no device."""

from __future__ import annotations

import math
import sys
from typing import Any

import pytest

from adacov.drivers.base import DriverTimeout, DriverUnavailable
from adacov.drivers.phidgets import PhidgetsLight, lux_from_volts

pytest.importorskip("Phidget22")
from Phidget22.ErrorCode import ErrorCode  # noqa: E402  (after the skip check)
from Phidget22.PhidgetException import PhidgetException  # noqa: E402


class FakePhidgetError(PhidgetException):
    """A PhidgetException that does not need the native library to be built."""

    def __init__(self, code: ErrorCode) -> None:
        Exception.__init__(self, code)
        self.code = code
        self.description = "Timed Out"
        self.details = "No Phidgets were detected at all."


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class FakeChannel:
    """Records the phidget22 calls the driver makes and lets a test fire the library's events."""

    def __init__(self, class_name: str, *, attach: bool = True, volts: float = 0.0) -> None:
        self.class_name = class_name
        self.attach_ok = attach
        self.volts = volts
        self.calls: list[tuple[str, Any]] = []
        self.handlers: dict[str, Any] = {}
        self.closed = False

    def __getattr__(self, name: str) -> Any:
        if name.startswith("setOn") and name.endswith("Handler"):
            return lambda fn: self.handlers.__setitem__(name[5:-7], fn)
        if name.startswith("set"):
            return lambda value: self.calls.append((name, value))
        raise AttributeError(name)

    def openWaitForAttachment(self, timeout_ms: int) -> None:
        self.calls.append(("openWaitForAttachment", timeout_ms))
        if not self.attach_ok:
            raise FakePhidgetError(ErrorCode.EPHIDGET_TIMEOUT)
        self.handlers["Attach"](self)

    def getVoltage(self) -> float:
        return self.volts

    def close(self) -> None:
        self.closed = True

    # what the library does on its thread
    def fire(self, event: str, *args: Any) -> None:
        self.handlers[event](self, *args)


def make(model: str, **kwargs: Any) -> tuple[PhidgetsLight, list[FakeChannel], FakeClock]:
    made: list[FakeChannel] = []
    clock = FakeClock()
    attach = kwargs.pop("attach", True)

    def factory(class_name: str) -> FakeChannel:
        made.append(FakeChannel(class_name, attach=attach))
        return made[-1]

    sensor = PhidgetsLight(model=model, clock=clock, channel_factory=factory, **kwargs)
    return sensor, made, clock


def test_constructor_does_no_io_and_validates() -> None:
    sensor, made, _ = make("1127")
    assert made == [] and not sensor.is_open
    with pytest.raises(ValueError, match="model"):
        PhidgetsLight(model="1128")


def test_1127_voltage_input_on_vint_port() -> None:
    sensor, made, clock = make("1127", serial_number=12345, hub_port=2, attach_timeout_s=0.25)
    sensor.open()
    ch = made[0]
    assert ch.class_name == "VoltageInput"
    assert ("setDeviceSerialNumber", 12345) in ch.calls
    assert ("setHubPort", 2) in ch.calls
    assert ("setIsHubPortDevice", True) in ch.calls
    assert ("openWaitForAttachment", 250) in ch.calls
    # the sensor type is set after attach (phidget22 resets it on attach)
    names = [c[0] for c in ch.calls]
    assert names.index("setSensorType") > names.index("openWaitForAttachment")
    assert ("setSensorType", 11270) in ch.calls
    assert ("setVoltageChangeTrigger", 0.0) in ch.calls  # report even when the light is steady
    assert ("setSensorValueChangeTrigger", 0.0) in ch.calls
    with pytest.raises(DriverTimeout, match="stale"):
        sensor.read()  # attached but nothing measured yet
    ch.volts = 2.5
    ch.fire("SensorChange", 500.0, None)
    clock.t += 0.5
    reading = sensor.read()
    assert reading.lux == pytest.approx(500.0)  # 200 lux per volt
    assert reading.stamp_s == pytest.approx(100.0)
    ch.fire("VoltageChange", 1.25)
    assert sensor.read().lux == pytest.approx(250.0)
    sensor.close()
    assert ch.closed and not sensor.is_open
    sensor.close()  # idempotent


def test_1127_on_interfacekit_is_not_a_hub_port_device() -> None:
    sensor, made, _ = make("1127", channel=3)
    sensor.open()
    assert ("setChannel", 3) in made[0].calls
    assert not any(c[0] in ("setHubPort", "setIsHubPortDevice") for c in made[0].calls)


def test_1143_logarithmic_formula() -> None:
    sensor, made, _ = make("1143")
    sensor.open()
    made[0].fire("VoltageChange", 2.0)
    assert sensor.read().lux == pytest.approx(math.exp(4.77 * 2.0 - 0.56905))
    assert ("setSensorType", 11430) in made[0].calls
    assert lux_from_volts("1143", 0.0) == pytest.approx(0.566, abs=1e-3)


def test_lux1000_light_sensor_channel() -> None:
    sensor, made, clock = make("lux1000", hub_port=0)
    sensor.open()
    ch = made[0]
    assert ch.class_name == "LightSensor"
    assert ("setIsHubPortDevice", True) not in ch.calls  # a VINT device, not the port itself
    assert ("setIlluminanceChangeTrigger", 0.0) in ch.calls
    ch.fire("IlluminanceChange", 321.5)
    assert sensor.read().lux == 321.5
    clock.t += 1.01
    with pytest.raises(DriverTimeout, match="old"):
        sensor.read()


def test_detach_makes_it_stale_and_reattach_resumes() -> None:
    sensor, made, clock = make("1127")
    sensor.open()
    ch = made[0]
    ch.fire("VoltageChange", 1.0)
    assert sensor.read().lux == pytest.approx(200.0)
    ch.fire("Detach")
    assert not sensor.attached
    with pytest.raises(DriverTimeout, match="detached"):
        sensor.read()
    ch.fire("VoltageChange", 2.0)  # a late event from the library still updates the value
    with pytest.raises(DriverTimeout, match="detached"):
        sensor.read()
    ch.fire("Attach")
    clock.t += 0.1
    ch.fire("VoltageChange", 3.0)
    assert sensor.read().lux == pytest.approx(600.0)


def test_bad_values_are_dropped_and_counted() -> None:
    sensor, made, _ = make("lux1000")
    sensor.open()
    made[0].fire("IlluminanceChange", float("nan"))
    made[0].fire("IlluminanceChange", -5.0)
    assert sensor.rejected == 2
    made[0].fire("Error", 0x1000, "saturation")
    assert sensor.errors == 1
    with pytest.raises(DriverTimeout):
        sensor.read()


def test_attach_timeout_is_typed_and_says_what_to_do() -> None:
    sensor, made, _ = make("1127", serial_number=7, attach=False)
    with pytest.raises(DriverTimeout, match="plug in the sensor") as info:
        sensor.open()
    assert isinstance(info.value, TimeoutError)
    assert "serial 7" in str(info.value)
    assert made[0].closed and not sensor.is_open


def test_missing_libusb_names_the_debian_package() -> None:
    def factory(class_name: str) -> Any:
        raise OSError("libusb-1.0.so.0: cannot open shared object file")

    sensor = PhidgetsLight(model="1127", channel_factory=factory)
    with pytest.raises(DriverUnavailable, match="libusb-1.0-0"):
        sensor.open()


def test_missing_package_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in list(sys.modules):
        if name.startswith("Phidget22"):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "Phidget22", None)  # makes the import fail
    sensor = PhidgetsLight(model="1127", channel_factory=lambda c: FakeChannel(c))
    with pytest.raises(DriverUnavailable, match=r"adacov\[phidgets\]"):
        sensor.open()


def _libusb_loads() -> bool:
    try:
        from Phidget22._phidget_support import PhidgetSupport

        PhidgetSupport.getDll()
    except OSError:
        return False
    return True


@pytest.mark.skipif(
    not _libusb_loads(), reason="libusb-1.0-0 missing: apt-get install libusb-1.0-0"
)
def test_real_library_without_a_device_times_out() -> None:
    sensor = PhidgetsLight(model="1127", attach_timeout_s=0.2)
    with pytest.raises(DriverTimeout, match="no Phidgets light sensor"):
        sensor.open()
    assert not sensor.is_open


def test_a_bad_address_is_unavailable_and_releases_the_channel() -> None:
    made: list[FakeChannel] = []

    class BadPort(FakeChannel):
        def setHubPort(self, port: int) -> None:
            raise FakePhidgetError(ErrorCode.EPHIDGET_INVALIDARG)

    def factory(class_name: str) -> FakeChannel:
        made.append(BadPort(class_name))
        return made[-1]

    sensor = PhidgetsLight(model="1127", hub_port=99, channel_factory=factory)
    with pytest.raises(DriverUnavailable, match="hub port 99"):
        sensor.open()
    assert made[0].closed and not sensor.is_open
