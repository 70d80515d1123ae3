"""Energy meters: NVML (GPU board energy), RAPL (CPU package), or none.

Never fabricates a number: without a readable counter the result is
``{"joules": None, "source": "unavailable", "reason": ...}``.
"""
from __future__ import annotations

import time
from pathlib import Path

RAPL_ROOT = Path("/sys/class/powercap")


class EnergyMeter:
    source = "unavailable"

    def __init__(self, reason: str = "no energy counter on this machine"):
        self.reason = reason
        self._t0 = 0.0

    def start(self) -> None:
        self._t0 = time.perf_counter()

    def read(self) -> float | None:  # pragma: no cover - overridden
        return None

    def stop(self) -> dict:
        window = time.perf_counter() - self._t0
        return {"joules": None, "source": self.source, "reason": self.reason, "window_s": window}


class _CounterMeter(EnergyMeter):
    def start(self) -> None:
        super().start()
        self._e0 = self.read()

    def stop(self) -> dict:
        e1 = self.read()
        window = time.perf_counter() - self._t0
        joules = e1 - self._e0
        if joules < 0 and self.wrap:  # the counter wrapped around
            joules += self.wrap
        return {"joules": joules, "source": self.source, "window_s": window}


class RaplMeter(_CounterMeter):
    source = "rapl"

    def __init__(self, zone: Path):
        super().__init__("")
        self.zone = zone
        self.wrap = int((zone / "max_energy_range_uj").read_text()) / 1e6

    def read(self) -> float:
        return int((self.zone / "energy_uj").read_text()) / 1e6


class NvmlMeter(_CounterMeter):
    source = "nvml"
    wrap = 0

    def __init__(self, handle, nvml):
        super().__init__("")
        self.handle, self.nvml = handle, nvml

    def read(self) -> float:  # mJ since the driver loaded; NotSupported before Volta
        return self.nvml.nvmlDeviceGetTotalEnergyConsumption(self.handle) / 1000.0


def energy_meter(device: str = "cpu", rapl_root: Path = RAPL_ROOT) -> EnergyMeter:
    """The best available meter for a device, or an 'unavailable' one saying why."""
    reasons = []
    if str(device).startswith("cuda"):
        try:
            import pynvml  # provided by nvidia-ml-py

            pynvml.nvmlInit()
            index = int(str(device).split(":")[1]) if ":" in str(device) else 0
            meter = NvmlMeter(pynvml.nvmlDeviceGetHandleByIndex(index), pynvml)
            meter.read()
            return meter
        except Exception as exc:  # noqa: BLE001 - any failure means: no NVML counter
            reasons.append(f"NVML: {type(exc).__name__}: {exc}")
    zone = rapl_root / "intel-rapl:0"
    try:
        meter = RaplMeter(zone)
        meter.read()
        return meter
    except FileNotFoundError:
        reasons.append(f"RAPL: no powercap zone {zone}")
    except PermissionError:
        reasons.append(f"RAPL: {zone}/energy_uj is not readable (root-only since Linux 5.10)")
    except (OSError, ValueError) as exc:
        reasons.append(f"RAPL: {exc}")
    return EnergyMeter("; ".join(reasons))
