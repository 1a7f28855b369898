"""The shipped Fast DDS profile (config/fastdds_loopback.xml) keeps every socket of the
node on loopback: each socket the node's process holds is duplicated out of it
(pidfd_getfd) and asked its family and local address; none may be bound off loopback.
And the node so configured still matches a LOCALHOST-discovery peer (this test)."""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

from .ros_helpers import spin_until

REPO = Path(__file__).resolve().parents[2]
PROFILE = REPO / 'config' / 'fastdds_loopback.xml'
SYS_PIDFD_OPEN, SYS_PIDFD_GETFD = 434, 438  # the same number on every Linux architecture


def sockets(pid: int) -> list[tuple[str, str, object]]:
    """(family, type, local address) of every socket that process ``pid`` holds."""
    libc = ctypes.CDLL(None, use_errno=True)
    pidfd = libc.syscall(SYS_PIDFD_OPEN, pid, 0)
    assert pidfd >= 0, f'pidfd_open: {os.strerror(ctypes.get_errno())}'
    out = []
    try:
        for fd in sorted(os.listdir(f'/proc/{pid}/fd'), key=int):
            try:
                if not os.readlink(f'/proc/{pid}/fd/{fd}').startswith('socket:['):
                    continue
            except OSError:
                continue  # closed meanwhile
            dup = libc.syscall(SYS_PIDFD_GETFD, pidfd, int(fd), 0)
            assert dup >= 0, f'pidfd_getfd: {os.strerror(ctypes.get_errno())}'
            with socket.socket(fileno=dup) as s:  # closes only our duplicate
                out.append((s.family.name, s.type.name, s.getsockname()))
    finally:
        os.close(pidfd)
    return out


def test_loopback_profile_keeps_every_socket_of_the_node_on_loopback(
    ros_env: dict[str, str],
) -> None:
    import rclpy
    from sensor_msgs.msg import JointState

    assert PROFILE.is_file()
    env = dict(ros_env)
    # SYSTEM_DEFAULT: rmw_fastrtps leaves the transports to the profile (with LOCALHOST
    # it adds a UDPv4 transport of its own, whose send sockets bind 0.0.0.0 and the LAN
    # address); the profile's discovery is unicast to 127.0.0.1 only
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SYSTEM_DEFAULT'
    env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(PROFILE)
    # fail-safe: were the profile not loaded, Fast DDS would fall back to its built-in
    # transports, here shared memory only (no socket at all), never to the LAN defaults
    env['FASTDDS_BUILTIN_TRANSPORTS'] = 'SHM'
    proc = subprocess.Popen(
        [str(Path(sys.executable).parent / 'sim_node')],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    rclpy.init()  # this process: LOCALHOST discovery, no profile (conftest's environment)
    probe = rclpy.create_node('phrii_network_probe')
    try:
        tq = probe.create_publisher(JointState, 'maestro/mcp_torque', 10)
        # matched both ways: participant and endpoint discovery went over the profile's
        # transports (the same that carry the topics)
        assert spin_until(
            probe,
            lambda: (
                tq.get_subscription_count() > 0
                and probe.count_publishers('phrii/relative_displacement') > 0
            ),
            60.0,
        ), 'the profiled node and a LOCALHOST peer did not discover each other'
        socks = sockets(proc.pid)  # all open by now: discovery went both ways
    finally:
        probe.destroy_node()
        rclpy.try_shutdown()
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=20)
    inet = [s for s in socks if s[0] in ('AF_INET', 'AF_INET6')]
    ports = [s for s in inet if s[1] == 'SOCK_DGRAM' and s[2][1] > 0]
    assert ports, f'no UDP port open: was the profile loaded? {socks}'
    # off loopback only sockets never bound (port 0: unreachable): Fast DDS opens three
    # for interface queries (IPFinder::getAllMACAddress) and keeps them
    off = [s for s in inet if s[2][0] not in ('127.0.0.1', '::1') and s[2][1] != 0]
    assert not off, f'sockets bound off loopback: {off} (all: {socks})'
    assert {s[0] for s in socks} <= {'AF_INET', 'AF_INET6', 'AF_UNIX', 'AF_NETLINK'}, socks
