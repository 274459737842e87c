"""Test helper: make the ray caster use Embree's kernels of an older instruction set than this CPU's.

Embree compiles SSE2, SSE4.2, AVX, AVX2 and AVX-512 kernels and picks the widest the CPU has; its device
configuration ``max_isa=<isa>`` caps it. embreex creates its device without a configuration, so this helper creates
one with ``rtcNewDevice`` (through ctypes, from the library embreex loads) and puts it into an embreex
``EmbreeDevice`` in place of the default one: the one pointer field of that extension type, checked by its size.
It lets one machine check that the data do not depend on which kernels Embree picked, as they would on another CPU.
"""

from __future__ import annotations

import ctypes
import glob
import os

import embreex
from embreex import rtcore as rtc

POINTER_OFFSET = 16  # after the object header (reference count, type): embreex's EmbreeDevice holds RTCDevice there


def _library():
    found = glob.glob(os.path.join(os.path.dirname(embreex.__file__), os.pardir, "embreex.libs", "libembree4*"))
    if not found:
        raise RuntimeError("no libembree4 beside embreex: cannot make a device with another configuration")
    lib = ctypes.CDLL(found[0])
    lib.rtcNewDevice.restype = ctypes.c_void_p
    lib.rtcNewDevice.argtypes = [ctypes.c_char_p]
    lib.rtcReleaseDevice.argtypes = [ctypes.c_void_p]
    return lib


def capped_device(max_isa: str) -> rtc.EmbreeDevice:
    """An embreex device whose Embree device is configured with ``max_isa=<max_isa>`` (e.g. ``sse2``, ``avx``)."""
    if rtc.EmbreeDevice.__basicsize__ != POINTER_OFFSET + ctypes.sizeof(ctypes.c_void_p):
        raise RuntimeError("embreex's EmbreeDevice has another layout than this helper knows")
    lib = _library()
    device = rtc.EmbreeDevice()
    new = lib.rtcNewDevice(f"max_isa={max_isa}".encode())
    if not new:
        raise RuntimeError(f"Embree refused the configuration max_isa={max_isa}")
    field = ctypes.c_void_p.from_address(id(device) + POINTER_OFFSET)
    lib.rtcReleaseDevice(field.value)
    field.value = new
    return device


def use_embree_isa(max_isa: str) -> None:
    """Make every ray caster built from now on, in this process, use Embree's ``max_isa`` kernels."""
    from voxbench.sim import raycast

    raycast._device = (os.getpid(), capped_device(max_isa))
