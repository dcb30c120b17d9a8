"""Device selection: 'auto' means the first CUDA device when present, else the CPU."""

from __future__ import annotations

import os

import warp as wp

from .errors import GlazeError


def resolve_device(name: str) -> wp.context.Device:
    """Return the Warp device for a config's ``simulation.device``."""
    init()
    if name == "auto":
        return wp.get_device("cuda:0" if wp.is_cuda_available() else "cpu")
    if name.startswith("cuda") and not wp.is_cuda_available():
        raise GlazeError(f"{name!r} requested but no CUDA device is available (use 'cpu' or 'auto')")
    try:
        return wp.get_device(name)
    except (RuntimeError, ValueError) as exc:
        raise GlazeError(f"{name!r}: {exc}") from None


def quiet_warp() -> None:
    """Silence Warp's start-up banner and module-load lines (``GLAZE_WARP_VERBOSE=1`` keeps them).

    Warp ≥ 1.20 filters its messages by ``wp.config.log_level`` (``wp.LOG_INFO`` by default: the
    banner and "Module ... load" lines are INFO); quiet sets ``wp.LOG_WARNING``, so warnings and
    errors still show. Warp 1.19 has no log level and a ``wp.config.quiet`` switch instead.
    """
    quiet = os.environ.get("GLAZE_WARP_VERBOSE", "") in ("", "0")
    if hasattr(wp, "LOG_WARNING"):
        wp.config.log_level = wp.LOG_WARNING if quiet else wp.LOG_INFO
    else:  # pragma: no cover - Warp 1.19
        wp.config.quiet = quiet


NO_DRIVER = "Warp CUDA warning: Could not find or load the NVIDIA CUDA driver. GPU execution will not be available."
"""What Warp's native library prints on stderr at start-up on a machine without an NVIDIA driver."""
_started = False


def init() -> None:
    """Initialise Warp (once).

    Quiet (``quiet_warp``), the one line Warp's native library writes to stderr on a machine without an NVIDIA
    driver (``NO_DRIVER``: expected on a CPU-only machine, and outside Warp's log level) is dropped; anything else
    it writes while starting is passed on."""
    global _started
    if _started:
        return
    if os.environ.get("GLAZE_WARP_VERBOSE", "") not in ("", "0"):
        wp.init()
        _started = True
        return
    import sys
    import tempfile

    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to filter
        wp.init()
        _started = True
        return
    with tempfile.TemporaryFile(mode="w+b") as caught:
        os.dup2(caught.fileno(), 2)
        try:
            wp.init()
        finally:  # what Warp wrote is passed on also when its start fails (it says why)
            os.dup2(saved, 2)
            os.close(saved)
            caught.seek(0)
            kept = [ln for ln in caught.read().decode(errors="replace").splitlines(keepends=True)
                    if ln.strip() != NO_DRIVER]
            if kept:
                sys.stderr.write("".join(kept))
    _started = True


def available_devices() -> list[str]:
    """Names of every device present ('cpu' always), for tests that run kernels everywhere."""
    init()
    return [d.alias for d in wp.get_devices()]


def free_memory(device: wp.context.Device) -> int | None:
    """Bytes the device can still allocate: CUDA's free memory, or the host's available memory
    (``MemAvailable``) for the CPU; None when unknown."""
    if device.is_cuda:
        return int(device.free_memory)
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError):
        return None
