"""ament_python package phrii_sim_node (colcon build, or pip install)."""

from glob import glob

from setuptools import Extension, find_packages, setup

PACKAGE = 'phrii_sim_node'
# `ros2 run PACKAGE EXE` runs PREFIX/lib/PACKAGE/EXE. pip ignores
# setup.cfg's install_scripts, so the executables are small wrapper scripts
# installed as data files (which keep their run bit) under lib/PACKAGE; the same
# entry points are console scripts on PATH too.
EXECUTABLES = {
    'sim_node': 'phrii_sim_node.live.sim_node:main',
}
COMMANDS = {
    'phrii-sim': 'phrii_sim_node.cli.sim:main',
    'phrii-replay': 'phrii_sim_node.live.replay:main',
    'phrii-design': 'phrii_sim_node.cli.design:main',
    'phrii-gap': 'phrii_sim_node.cli.gap:main',
    'phrii-batch': 'phrii_sim_node.cli.batch:main',
}

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={PACKAGE: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'lib/{PACKAGE}', sorted(glob('scripts/*'))),
        (f'share/{PACKAGE}/launch', sorted(glob('launch/*.launch.py'))),
        # the shipped model networks and node parameters (repo-level config/)
        (
            f'share/{PACKAGE}/config',
            sorted(glob('../../config/*.yaml') + glob('../../config/*.xml')),
        ),
    ],
    # the compiled Newton kernel: plain C on the CPython API, no numpy headers needed
    ext_modules=[
        Extension(
            f'{PACKAGE}.core._kernel',
            [f'{PACKAGE}/core/_kernel.c'],
            # -O3 vectorises the LU's row updates: element-wise, so the same bits as -O2
            # (ISO C mode keeps floating-point contraction off)
            extra_compile_args=['-O3', '-std=c99'],
        )
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='phrii developers',
    description='PHRII model core, live estimation node, design optimiser, gap workflow',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [f'{k} = {v}' for k, v in {**EXECUTABLES, **COMMANDS}.items()],
    },
)
