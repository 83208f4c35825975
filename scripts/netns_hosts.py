"""Test hosts on one machine: network namespaces joined by a bridge, each with its own address
in a private test subnet, for checking what crosses a network (tests/test_hosts.py, scripts/bench.py).

Needs root and iproute2. Everything it makes is named bcith-<pid>-*, only lives inside the
namespaces it creates, and is removed on the way out; leftovers of killed runs are removed
on the way in.
"""
import contextlib
import os
import signal
import subprocess

PREFIX = "bcith-"
SUBNET = "10.231.{pid}.{host}/24"


def ip(*args, check=True):
    return subprocess.run(["ip", *args], check=check, capture_output=True, text=True)


def remove_leftovers() -> None:
    for line in ip("netns", "list").stdout.splitlines():
        name = line.split()[0] if line.split() else ""
        if name.startswith(PREFIX):
            pid = int(name.split("-")[1])
            if not os.path.exists(f"/proc/{pid}"):
                ip("netns", "del", name, check=False)


class Hosts:
    """`n` namespaces on a bridge (in a namespace of its own): host k has address 10.231.P.(k+1)."""

    def __init__(self, n: int):
        self.tag = f"{PREFIX}{os.getpid()}"
        self.names = [f"{self.tag}-h{k}" for k in range(n)]
        self.switch = f"{self.tag}-sw"
        self.addresses = [SUBNET.format(pid=os.getpid() % 250, host=k + 1).split("/")[0] for k in range(n)]

    def create(self) -> None:
        ip("netns", "add", self.switch)
        ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
        ip("-n", self.switch, "link", "set", "br0", "up")
        for k, name in enumerate(self.names):
            ip("netns", "add", name)
            ip("-n", name, "link", "set", "lo", "up")
            ip("-n", name, "link", "add", "eth0", "type", "veth", "peer", "name", f"port{k}", "netns", self.switch)
            ip("-n", self.switch, "link", "set", f"port{k}", "master", "br0", "up")
            ip("-n", name, "addr", "add", SUBNET.format(pid=os.getpid() % 250, host=k + 1), "dev", "eth0")
            ip("-n", name, "link", "set", "eth0", "up")
            ip("-n", name, "route", "add", "224.0.0.0/4", "dev", "eth0")  # DDS discovery is multicast

    def remove(self) -> None:
        for name in [*self.names, self.switch]:
            ip("netns", "del", name, check=False)

    def link(self, k: int, up: bool) -> None:
        """Plug host k's cable in or out."""
        ip("-n", self.names[k], "link", "set", "eth0", "up" if up else "down")

    def power_off(self, k: int) -> None:
        """Host k loses power: every process in it is killed at once (SIGKILL), nothing shuts down."""
        for pid in ip("netns", "pids", self.names[k]).stdout.split():
            with contextlib.suppress(ProcessLookupError):
                os.kill(int(pid), signal.SIGKILL)

    def received_bytes(self, k: int) -> int:
        return int(ip("-n", self.names[k], "-j", "-s", "link", "show", "eth0").stdout.split('"rx":{"bytes":')[1]
                   .split(",")[0])

    def command(self, k: int, argv: list) -> list:
        """argv run on host k; Fast DDS on UDP only, so that nothing goes through shared memory."""
        return ["ip", "netns", "exec", self.names[k], "env", "FASTDDS_BUILTIN_TRANSPORTS=UDPv4", *argv]


@contextlib.contextmanager
def network_hosts(n: int):
    remove_leftovers()
    hosts = Hosts(n)
    try:
        hosts.create()
        yield hosts
    finally:
        hosts.remove()
