"""Keep DDS traffic on this machine and give every run its own ROS domain.

Parallel runs (two `make test` in two clones, a test beside a demo) must never see each
other's topics. A domain id is claimed with a lock file naming the owner's PID; a file
whose owner is dead is stale and reclaimed. Used by the Makefile, the tests and the
benches. No ROS imports: this runs before the venv exists.
"""

from __future__ import annotations

import argparse
import errno
import os
import tempfile
from pathlib import Path

# Linux: domains above 101 put participant ports in the ephemeral range (ROS 2 docs).
DOMAIN_IDS = range(1, 102)
LOCK_DIR = Path(tempfile.gettempdir()) / "fault_monitor_ros_domains"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except OSError as exc:
        return exc.errno == errno.EPERM
    return True


def claim_domain_id(owner_pid: int | None = None) -> int:
    """Claim a ROS domain id no other live run holds; it stays claimed while owner_pid lives."""
    owner = os.getpid() if owner_pid is None else owner_pid
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    start = owner % len(DOMAIN_IDS)
    ids = list(DOMAIN_IDS)
    for domain in ids[start:] + ids[:start]:
        lock = LOCK_DIR / f"{domain}.pid"
        for _ in range(2):
            try:
                fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                try:
                    holder = int(lock.read_text().strip() or "0")
                except (OSError, ValueError):
                    holder = 0
                if holder and _alive(holder):
                    break
                lock.unlink(missing_ok=True)  # stale: its owner is gone
                continue
            with os.fdopen(fd, "w") as f:
                f.write(str(owner))
            return domain
    raise RuntimeError(f"no free ROS domain id in {DOMAIN_IDS} (locks in {LOCK_DIR})")


def release_domain_id(domain: int) -> None:
    """Give a claimed domain id back."""
    (LOCK_DIR / f"{domain}.pid").unlink(missing_ok=True)


def localhost_env(domain: int, base: dict[str, str] | None = None) -> dict[str, str]:
    """Environment for a child process: DDS on localhost only, in `domain`."""
    env = dict(os.environ if base is None else base)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain)
    env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; the range above replaces it
    return env


def main() -> None:
    parser = argparse.ArgumentParser(description="Claim a free ROS domain id and print it.")
    parser.add_argument("--owner", type=int, default=None,
                        help="PID that holds the claim (default: the parent process, e.g. make)")
    args = parser.parse_args()
    print(claim_domain_id(args.owner if args.owner is not None else os.getppid()))


if __name__ == "__main__":
    main()
