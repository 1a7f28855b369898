"""The three packages build and install with colcon (from PyPI, on the pip ROS 2 wheels),
and the installed ``lib/PKG/EXE`` layout runs the nodes: sim_node answers a replayed
session over DDS, indentation_node turns a bag into a map.

On demand (about a minute and a half of CPU): ``PHRII_COLCON=1 pytest
test/workspace/test_colcon.py``. colcon is installed into a venv of its own, which also
sees this venv's packages (the ROS wheels, setuptools, the rosidl generators)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
COLCON = ('colcon-core==0.21.3', 'colcon-ros==0.5.0', 'colcon-common-extensions==0.3.0')

pytestmark = pytest.mark.skipif(
    os.environ.get('PHRII_COLCON') != '1', reason='colcon build: on demand (PHRII_COLCON=1)'
)


def _sh(args: list[str], env: dict[str, str], cwd: Path, timeout: float = 600) -> str:
    p = subprocess.run(args, env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, (
        f'{args[:3]} exit {p.returncode}:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}'
    )
    return p.stdout


def _colcon(tmp: Path) -> Path:
    venv = tmp / 'colcon-venv'
    uv = Path(sys.executable).parent / 'uv'
    base = getattr(sys, '_base_executable', sys.executable)
    if uv.exists():
        subprocess.run([str(uv), 'venv', '-q', '--python', base, str(venv)], check=True)
        subprocess.run(
            [str(uv), 'pip', 'install', '-q', '--python', str(venv / 'bin' / 'python'), *COLCON],
            check=True,
        )
    else:
        subprocess.run([base, '-m', 'venv', str(venv)], check=True)
        subprocess.run([str(venv / 'bin' / 'pip'), 'install', '-q', *COLCON], check=True)
    site = next((venv / 'lib').glob('python3*/site-packages'))
    (site / 'phrii_ros_wheels.pth').write_text(sysconfig.get_paths()['purelib'] + '\n')
    return venv / 'bin' / 'colcon'


def _setup_env(ws: Path, env: dict[str, str]) -> dict[str, str]:
    """The environment after ``source install/setup.bash``."""
    out = subprocess.run(
        ['bash', '-c', 'source install/setup.bash && env -0'],
        cwd=ws,
        env=env,
        capture_output=True,
        check=True,
    ).stdout.decode()
    return dict(kv.split('=', 1) for kv in out.split('\0') if '=' in kv)


def test_colcon_build_installs_nodes_that_run(tmp_path: Path, ros_env: dict[str, str]) -> None:
    # a workspace as on a robot's computer: this repository cloned into ws/src (the
    # packages install the repository's config/ as their share/PKG/config)
    ws = tmp_path / 'ws'
    files = subprocess.run(
        ['git', 'ls-files', 'src', 'config'], cwd=REPO, capture_output=True, text=True, check=True
    ).stdout.split()
    for f in files:
        (ws / 'src' / 'phrii' / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / f, ws / 'src' / 'phrii' / f)
    colcon = _colcon(tmp_path)
    env = dict(ros_env)
    prefix = sys.prefix
    env['PATH'] = f'{Path(sys.executable).parent}{os.pathsep}{env.get("PATH", "")}'
    env['CMAKE_PREFIX_PATH'] = prefix  # where the wheels keep ament_cmake and rosidl
    t0 = time.monotonic()
    log = _sh(
        [
            str(colcon),
            'build',
            '--event-handlers',
            'console_direct-',
            '--cmake-args',
            f'-DPython3_EXECUTABLE={sys.executable}',
            '-DBUILD_TESTING=OFF',
        ],
        env,
        ws,
    )
    print(f'colcon build: {time.monotonic() - t0:.1f} s')
    assert 'Summary: 3 packages finished' in log, log[-2000:]
    run_env = _setup_env(ws, env)
    # the installed packages are the ones imported, not this venv's
    where = _sh(
        [
            'python3',
            '-c',
            'import phrii_msgs, phrii_sim_node.core.kernel as k, phrii_indentation; '
            'print(phrii_msgs.__file__); print(k.__file__); print(phrii_indentation.__file__)',
        ],
        run_env,
        ws,
    )
    for line in where.split():
        assert line.startswith(str(ws / 'install')), where
    install = ws / 'install'

    # sim_node from lib/PKG/EXE answers a replay in lockstep
    node = subprocess.Popen(
        [
            str(install / 'phrii_sim_node' / 'lib' / 'phrii_sim_node' / 'sim_node'),
            '--ros-args',
            '-p',
            'use_sim_time:=true',
            '-p',
            'ack_inputs:=true',
        ],
        env=run_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        out = _sh(
            [
                str(install / 'phrii_sim_node' / 'bin' / 'phrii-replay'),
                str(REPO / 'bags' / 'session' / 'maestro_session'),
                '--attach',
                '--lockstep',
                '--duration',
                '0.05',
                '-o',
                str(tmp_path / 'estimates'),
            ],
            run_env,
            ws,
            timeout=180,
        )
        assert '51 torque inputs, 51 estimates (51 valid)' in out, out
    finally:
        node.send_signal(signal.SIGINT)
        _, err = node.communicate(timeout=30)
    assert node.returncode == 0, err[-2000:]
    assert str(install / 'phrii_sim_node' / 'share') in err, err[-2000:]  # its own config

    # indentation_node from lib/PKG/EXE turns a bag into a map
    out_map = tmp_path / 'map.yaml'
    ind = subprocess.Popen(
        [
            str(install / 'phrii_indentation' / 'lib' / 'phrii_indentation' / 'indentation_node'),
            '--ros-args',
            '-p',
            f'bag_path:={REPO / "bags" / "indentation" / "small_sqlite3"}',
            '-p',
            f'output_path:={out_map}',
        ],
        env=run_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from phrii_msgs.msg import StiffnessMap

    from .ros_helpers import spin_until

    got: list[StiffnessMap] = []
    rclpy.init()
    try:
        probe = rclpy.create_node('phrii_colcon_probe')
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        probe.create_subscription(StiffnessMap, '/stiffness_map', got.append, latched)
        spin_until(probe, lambda: bool(got) or ind.poll() is not None, timeout=60.0)
        probe.destroy_node()
    finally:
        rclpy.try_shutdown()
        ind.send_signal(signal.SIGINT)
        _, err = ind.communicate(timeout=30)
    assert got and len(got[0].id) == 3, err[-2000:]  # the bag's three points
    assert out_map.exists() and ind.returncode == 0, err[-2000:]
