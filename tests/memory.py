"""A process's resident memory from /proc: now, and its peak since the last reset."""

from __future__ import annotations

from pathlib import Path

MIB = 1024 * 1024


def _status(pid: int | str, field: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) * 1024  # kB
    raise KeyError(field)


def rss(pid: int | str = "self") -> int:
    return _status(pid, "VmRSS")


def peak(pid: int | str = "self") -> int:
    """VmHWM: the most resident memory the process has had (since `reset_peak`)."""
    return _status(pid, "VmHWM")


def reset_peak(pid: int | str = "self") -> None:
    """Start the peak again from the present resident size (Linux: clear_refs 5)."""
    Path(f"/proc/{pid}/clear_refs").write_text("5")
