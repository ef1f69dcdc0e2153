"""Build and load the native batch-1 RSSM kernel (``rssm_kernel.c``) with the system C compiler.

The kernel is compiled once per source, compiler, flags and CPU (``-O3 -march=native``) into a cache
folder (``$ROPEDREAMER_CACHE``, default ``~/.cache/ropedreamer``) and loaded with ctypes; a
build takes about a second. Without a working compiler (``$CC``, default ``gcc``) :func:`load`
returns ``None`` with the reason in :func:`unavailable_reason`, and callers use PyTorch instead.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import subprocess
import tempfile
from pathlib import Path

SOURCE = Path(__file__).with_name("rssm_kernel.c")
FLAGS = ["-O3", "-shared", "-fPIC", "-pthread", "-std=c11"]


def _flags() -> list[str]:
    """Compiler flags; ``$ROPEDREAMER_MARCH`` overrides ``-march=native`` (e.g. ``x86-64``)."""
    return [*FLAGS, f"-march={os.environ.get('ROPEDREAMER_MARCH', 'native')}"]


class Linear(ctypes.Structure):
    """``Linear`` of rssm_kernel.c: fp16 weights ``(n_out, ld)``, fp32 bias or NULL."""

    _fields_ = [("w", ctypes.c_void_p), ("b", ctypes.c_void_p), ("n_out", ctypes.c_int), ("n_in", ctypes.c_int)]


class LatentNet(ctypes.Structure):
    """``LatentNet`` of rssm_kernel.c: the GRU and the prior mean."""

    _fields_ = [
        ("d_rnn", ctypes.c_int),
        ("d_z", ctypes.c_int),
        ("gru_z", Linear),
        ("gru_hh", Linear),
        ("prior", Linear * 3),
    ]


class StateNet(ctypes.Structure):
    """``StateNet`` of rssm_kernel.c: RopeDreamer-Res's state step."""

    _fields_ = [
        ("n_points", ctypes.c_int),
        ("n_modes", ctypes.c_int),
        ("grasp_width", ctypes.c_float),
        ("link", ctypes.c_float),
        ("pre_h", Linear),
        ("pre_z", Linear),
        ("encoder", Linear),
        ("folded", Linear),
        ("hidden", Linear * 2),
        ("out", Linear),
        ("modes", ctypes.c_void_p),
    ]


def _compiler() -> str:
    return os.environ.get("CC", "gcc")


@functools.lru_cache(maxsize=None)
def cpu_flags() -> str:
    """The CPU's feature line of /proc/cpuinfo (``flags`` on x86, ``Features`` on Arm); empty if unreadable."""
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            return next((line for line in cpuinfo if line.startswith(("flags", "Features"))), "")
    except OSError:
        return ""


def _cache_dir() -> Path:
    root = os.environ.get("ROPEDREAMER_CACHE") or Path.home() / ".cache" / "ropedreamer"
    return Path(root) / "native"


_REASON: list[str] = []


def unavailable_reason() -> str | None:
    """Why :func:`load` returned ``None`` (``None`` when it did not)."""
    return _REASON[0] if _REASON else None


def _build(target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        partial = Path(tmp) / target.name
        command = [_compiler(), *_flags(), str(SOURCE), "-o", str(partial), "-lm"]
        done = subprocess.run(command, capture_output=True, text=True, timeout=120)
        if done.returncode:
            raise OSError(f"{' '.join(command)} failed: {done.stderr.strip()[-500:]}")
        os.replace(partial, target)  # atomic: concurrent builders never load a half-written file


@functools.lru_cache(maxsize=None)
def load() -> ctypes.CDLL | None:
    """The compiled kernel, building it on first use; ``None`` when it cannot be built or loaded."""
    key = hashlib.sha256(
        b"\0".join(
            [SOURCE.read_bytes(), _compiler().encode(), " ".join(_flags()).encode(), cpu_flags().encode()]
            + [platform.machine().encode()]
        )
    ).hexdigest()[:16]
    target = _cache_dir() / f"rssm_kernel_{key}.so"
    try:
        if not target.exists():
            _build(target)
        library = ctypes.CDLL(str(target))
    except (OSError, subprocess.SubprocessError) as error:
        _REASON[:] = [f"native kernel unavailable ({error}); using PyTorch"]
        return None
    library.rssm_rollout.restype = None
    structs = [ctypes.POINTER(LatentNet), ctypes.POINTER(StateNet)]
    library.rssm_rollout.argtypes = structs + [ctypes.c_int] + [ctypes.c_void_p] * 8 + [ctypes.c_int]
    sizes = (library.rssm_sizeof_latent(), library.rssm_sizeof_state())
    for struct, size in zip((LatentNet, StateNet), sizes):
        if ctypes.sizeof(struct) != size:
            raise RuntimeError(f"{struct.__name__}: ctypes mirror is {ctypes.sizeof(struct)} bytes, C has {size}")
    _REASON.clear()
    return library
