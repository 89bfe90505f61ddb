"""Which ROS 2 domain a launch runs in: a free one, claimed for the launch's whole life.

Two launches that share a domain cross-talk (each fleet simulator's ``/clock`` drives the other's
nodes, both recorders hear both fleets). A simulated-time launch therefore runs in a domain of
its own:

- **Claim**: an exclusive ``flock`` on ``<LOCK_DIR>/domain-<id>.lock``. The lock belongs to the
  open file, which the launcher passes to every node it starts (``pass_fds``), so the domain stays
  claimed until the last process of the launch has ended, even when the launcher is killed.
  Another circform launch, or a test holding :func:`claim_domain`, cannot take it meanwhile.
- **Probe**: the UDP ports Fast DDS gives a domain's participants on this host (RTPS port
  mapping: ``7400 + 250 * domain + 10 + 2 * participant`` for discovery, ``+ 1`` for user data,
  ``7400 + 250 * domain`` for multicast discovery). A port that cannot be bound means a ROS 2
  participant that is not ours (``ros2 topic echo``, another tool, a robot driver) is on the
  domain; the domain is not free.

Without ``--domain-id`` a launch takes the first free domain from :data:`DOMAIN_IDS` (high ids
first: their ports are outside Linux's ephemeral range, and tools default to low ids). An
explicit domain that is claimed or probed busy is refused with one line.

Limits: the probe sees participants of this host only (with ``LOCALHOST`` discovery, the only ones
that could cross-talk); a participant that joins after the probe and does not use the lock can
still cross-talk.
"""

from __future__ import annotations

import errno
import fcntl
import os
import socket
import tempfile
from dataclasses import dataclass
from pathlib import Path

from circform.errors import ConfigError, StateError

LOCK_DIR_ENV = "CIRCFORM_ROS_LOCK_DIR"
"""Environment variable that moves the lock files (default: ``<tmp>/circform-ros-domains``)."""

MAX_DOMAIN_ID = 232
"""Largest domain id whose RTPS ports fit in 16 bits (Fast DDS refuses larger ones)."""

DOMAIN_IDS = tuple(range(MAX_DOMAIN_ID, 0, -1))
"""Domains a launch may pick by itself, in the order tried (0, the ROS default, is never picked)."""

PORT_BASE, DOMAIN_GAIN, UNICAST_OFFSET, PARTICIPANT_GAIN = 7400, 250, 10, 2
"""Fast DDS's default RTPS port mapping (PB, DG, d1, PG)."""

MAX_PROBED_PARTICIPANTS = 120
"""Participant ids probed per domain (Fast DDS numbers a host's participants from 0)."""


def lock_dir() -> Path:
    """The folder of the lock files (created world-writable, like ``/tmp``)."""
    default = Path(tempfile.gettempdir()) / "circform-ros-domains"
    path = Path(os.environ.get(LOCK_DIR_ENV) or default)
    if not path.is_dir():
        path.mkdir(parents=True, exist_ok=True)
        try:
            path.chmod(0o1777)
        except OSError:
            pass
    return path


def domain_ports(domain_id: int) -> list[int]:
    """The UDP ports Fast DDS binds on this host for participants of ``domain_id``."""
    base = PORT_BASE + DOMAIN_GAIN * domain_id
    ports = [base]  # multicast discovery (SUBNET discovery)
    for p in range(MAX_PROBED_PARTICIPANTS):
        port = base + UNICAST_OFFSET + PARTICIPANT_GAIN * p
        if port + 1 > 65535:
            break
        ports += [port, port + 1]
    return ports


def busy_port(domain_id: int) -> int | None:
    """The first port of ``domain_id`` that another socket holds on this host, else None."""
    for port in domain_ports(domain_id):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            try:
                sock.bind(("0.0.0.0", port))
            except OSError as exc:
                if exc.errno == errno.EADDRINUSE:
                    return port
                raise
    return None


@dataclass
class DomainClaim:
    """A claimed domain: ``fd`` holds the lock; pass it to child processes to extend the claim."""

    domain_id: int
    fd: int
    lock_file: Path | None
    """None: a domain used without a claim (real robots)."""

    def inherit(self) -> tuple[int, ...]:
        """The file descriptors a child must inherit to extend the claim (``pass_fds``)."""
        return (self.fd,) if self.fd >= 0 else ()

    def release(self) -> None:
        """Give the domain back (the children that inherited ``fd`` keep it until they end)."""
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1

    def __enter__(self) -> DomainClaim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _lock(domain_id: int) -> DomainClaim | None:
    path = lock_dir() / f"domain-{domain_id}.lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return DomainClaim(domain_id, fd, path)


def check_domain_id(domain_id: object, field: str = "domain_id") -> int:
    """``domain_id`` as an int in 0..:data:`MAX_DOMAIN_ID`, else ConfigError."""
    if isinstance(domain_id, bool) or not isinstance(domain_id, int):
        raise ConfigError(field, domain_id, f"expected an integer in 0..{MAX_DOMAIN_ID}")
    if not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise ConfigError(field, domain_id, f"must be an integer in 0..{MAX_DOMAIN_ID}")
    return domain_id


def claim_domain(
    domain_id: int | None = None, *, probe: bool = True, field: str = "--domain-id"
) -> DomainClaim:
    """Claim ``domain_id``, or the first free domain of :data:`DOMAIN_IDS` when None.

    ``probe = False`` skips the port probe (real robots: their drivers are expected on the
    domain), keeping only the lock against other circform launches.

    Raises:
        ConfigError: ``domain_id`` is claimed by another launch or has foreign participants.
        StateError: no domain is free.
    """
    if domain_id is not None:
        domain_id = check_domain_id(domain_id, field)
        claim = _lock(domain_id)
        if claim is None:
            raise ConfigError(
                field,
                domain_id,
                "in use by another circform launch on this host; leave it out to get a free domain",
            )
        port = busy_port(domain_id) if probe else None
        if port is not None:
            claim.release()
            raise ConfigError(
                field,
                domain_id,
                f"in use: a ROS 2 participant on this host holds its UDP port {port}; "
                "leave it out to get a free domain",
            )
        return claim
    for candidate in DOMAIN_IDS:
        claim = _lock(candidate)
        if claim is None:
            continue
        if probe and busy_port(candidate) is not None:
            claim.release()
            continue
        return claim
    raise StateError(
        f"no free ROS 2 domain on this host (tried {len(DOMAIN_IDS)}); see {lock_dir()}"
    )
