"""Child processes started and stopped the same way by the demo, the benches and the tests.

`stop` asks first (SIGINT, what Ctrl-C sends: every node of the package then shuts down
cleanly and a recorder closes its bag) and kills only a process that does not finish in time.
"""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path


def start(args: list[str], env: dict[str, str], log: Path, cwd: Path | None = None) -> subprocess.Popen:
    """Start `args` with stdout and stderr into `log`."""
    log.parent.mkdir(parents=True, exist_ok=True)
    handle = open(log, "wb")
    proc = subprocess.Popen(args, env=env, stdout=handle, stderr=subprocess.STDOUT, cwd=cwd)
    handle.close()  # the child holds its own descriptor
    proc.log_path = log  # type: ignore[attr-defined]
    return proc


def stop(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT, then SIGKILL after `timeout` seconds; the exit status."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def log_tail(proc: subprocess.Popen, characters: int = 2000) -> str:
    path = getattr(proc, "log_path", None)
    return Path(path).read_text(errors="replace")[-characters:] if path else ""
