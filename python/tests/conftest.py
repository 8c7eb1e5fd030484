"""Fixtures: the nxt-learn binary and a virtual brick on a pseudo-terminal.

A test whose tool is missing skips with ``SKIPPED: <what> (<why>)``, except under
``CI=true``, where it fails: CI builds every tool, so a missing one means the set-up broke.
"""

import os
import pathlib
import shutil
import subprocess
import sys

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]


def in_ci():
    return os.environ.get("CI") in ("true", "1")


def _tool_log(line):
    path = os.environ.get("NXT_LEARN_TOOL_LOG")
    if path:
        with open(path, "a") as f:
            f.write(line + "\n")


def skip(what, why):
    _tool_log(f"SKIPPED  python: {what} ({why})")
    if in_ci():
        pytest.fail(f"SKIPPED under CI=true, which counts as a failure: {what} ({why})")
    sys.stderr.write(f"SKIPPED: {what} ({why})\n")
    pytest.skip(f"{what} ({why})")


@pytest.fixture(scope="session")
def nxt_learn_bin():
    """The nxt-learn binary: $NXT_LEARN_BIN, target/debug or target/release, or PATH."""
    candidates = [os.environ.get("NXT_LEARN_BIN")]
    candidates += [str(REPO / "target" / p / "nxt-learn") for p in ("debug", "release")]
    candidates.append(shutil.which("nxt-learn"))
    for c in candidates:
        if c and os.access(c, os.X_OK):
            return c
    skip("the nxt-learn binary", "build it with `cargo build` or set NXT_LEARN_BIN")


class PtyBrick:
    """`nxt-learn virtual-brick --pty` in the background; `port` is its bt: selector."""

    def __init__(self, binary, latency):
        self.proc = subprocess.Popen(
            [binary, "virtual-brick", "--pty", "--latency", latency],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        line = self.proc.stdout.readline().strip()
        if not line.startswith("/"):
            self.close()
            raise RuntimeError(f"virtual-brick printed {line!r}, not a pty path")
        self.port = f"bt:{line}"
        # The wait for each reply, for the envs on it. A real brick answers in milliseconds
        # or not at all; this one is a process on a shared host, and under `stress --cpu 4`
        # (scripts/suite-under-load) it answered later than the default 1 s.
        self.timeout = 10.0

    def close(self):
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()


@pytest.fixture
def pty_brick(nxt_learn_bin):
    if sys.platform == "win32":
        skip("virtual-brick --pty", "pseudo-terminals are Unix-only")
    b = PtyBrick(nxt_learn_bin, "bluetooth")
    _tool_log("ran      python: virtual-brick --pty")
    yield b
    b.close()
