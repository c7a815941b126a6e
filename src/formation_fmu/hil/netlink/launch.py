"""Start robot sides and proxies as child processes and stop them (tests, benchmarks, figures).

Every child is started with its own ``--duration`` bound, waited for until it
prints its address (bounded), and stopped by :func:`stop` (SIGTERM, then
SIGKILL after a bounded wait), so nothing is left running.
"""
import os
import re
import select
import signal
import subprocess
import sys
import time
from contextlib import contextmanager

_ADDRESS = re.compile(r"listening on (udp://[\d.]+:\d+)")


class Child:
    """A child process with the URL it printed and every line of its output so far."""

    def __init__(self, args, ready_timeout=30.0):
        self.args = list(args)
        self.proc = subprocess.Popen(self.args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, bufsize=1, start_new_session=True)
        self.lines = []
        self._partial = b""           # a line read in part (wait_for reads the descriptor)
        self.url = None
        try:
            self.url = self.wait_for(_ADDRESS, ready_timeout).group(1)
        except BaseException:
            stop(self)
            raise

    def wait_for(self, pattern, timeout):
        """The first match of *pattern* in a new output line, waiting at most *timeout* [s]."""
        pattern = re.compile(pattern) if isinstance(pattern, str) else pattern
        end = time.monotonic() + timeout
        for line in self.lines:
            m = pattern.search(line)
            if m:
                return m
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"{' '.join(self.args[:6])}...: no line matching "
                                   f"{pattern.pattern!r} within {timeout:g} s; output: "
                                   f"{self.lines[-5:]}")
            r, _, _ = select.select([self.proc.stdout], [], [], left)
            if not r:
                continue
            # the file descriptor itself: a buffered readline() may take several lines at
            # once, and select() then waits for more while they sit in the buffer
            chunk = os.read(self.proc.stdout.fileno(), 65536)
            if not chunk:
                raise RuntimeError(f"{' '.join(self.args[:6])}... exited "
                                   f"({self.proc.wait()}) before printing {pattern.pattern!r}; "
                                   f"output: {self.lines[-5:]}")
            *lines, self._partial = (self._partial + chunk).split(b"\n")
            found = None
            for line in lines:
                text = line.decode("utf-8", "replace")
                self.lines.append(text)
                found = found or pattern.search(text)
            if found:
                return found

    def wait(self, timeout):
        """Wait for the exit (bounded); collect the rest of the output; return the exit code."""
        try:
            out, _ = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            stop(self)
            raise
        self.lines += (self._partial.decode("utf-8", "replace") + out).splitlines()
        self._partial = b""
        self.stopped = True           # exited, its output collected: stop() has nothing to do
        return self.proc.returncode


def stop(child, timeout=10.0):
    """SIGTERM, wait up to *timeout* [s], then SIGKILL; collect the output.  Idempotent."""
    p = child.proc
    if getattr(child, "stopped", False):
        return p.returncode           # its output is collected already
    child.stopped = True
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            out, _ = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            out, _ = p.communicate(timeout=timeout)
    else:
        out, _ = p.communicate()
    child.lines += (getattr(child, "_partial", b"").decode("utf-8", "replace")
                    + (out or "")).splitlines()
    return p.returncode


def _cli():
    return [sys.executable, "-m", "formation_fmu.cli"]


def robot(system, robot_id, *options, port=0, duration=120.0):
    """``formation hil robot --id ROBOT_ID --port PORT --system SYSTEM --duration ...``."""
    return Child(_cli() + ["hil", "robot", "--id", str(robot_id), "--port", str(port),
                           "--system", str(system), "--duration", str(duration), *options])


def proxy(url, *options, duration=120.0):
    """``formation hil proxy --robot URL ...`` (prints the URL the controller should use)."""
    return Child(_cli() + ["hil", "proxy", "--robot", url, "--duration", str(duration),
                           *options])


class Busy:
    """A busy loop at normal priority (no address): a load made for a measurement."""

    def __init__(self, seconds):
        self.args = [sys.executable, "-c", "import time\nend = time.monotonic() + "
                     f"{float(seconds)!r}\nwhile time.monotonic() < end: pass"]
        self.proc = subprocess.Popen(self.args, stdout=subprocess.DEVNULL, start_new_session=True)
        self.lines, self.url = [], None


def busy(seconds):
    """A process spinning for at most *seconds* [s] (stop it with :func:`stop`)."""
    return Busy(seconds)


@contextmanager
def children():
    """A list to append children to; every one is stopped when the block ends."""
    started = []
    try:
        yield started
    finally:
        for c in reversed(started):
            stop(c)

