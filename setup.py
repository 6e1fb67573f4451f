"""setuptools/ament_python build script for the memsgyro_sim ROS 2 package."""

import os

from setuptools import find_packages, setup

package_name = 'memsgyro_sim'


def config_data_files(root='config'):
    """Map every file under ``root`` to ``share/<pkg>/<same relative dir>``, keeping subfolders."""
    entries = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith(('.', '__')))
        files = sorted(
            os.path.join(dirpath, name) for name in filenames
            if not name.startswith('.') and not name.endswith(('~', '.pyc')))
        if files:
            entries.append((os.path.join('share', package_name, dirpath), files))
    return entries


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['tests', 'tests.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ] + config_data_files(),
    install_requires=[
        'setuptools',
        'numpy',
        'scipy',
        'pyyaml',
        'mcap',
        'mcap-ros2-support',
        'rosbags',
        'zstandard',
        'lz4',
        'allantools',
        'matplotlib',
        'dask[distributed]',
        'pandas',
        'pyarrow',
        'numba',
        'llvmlite',
        'pydantic>=2',
        'tqdm',
    ],
    zip_safe=False,
    maintainer='memsgyro_sim developers',
    maintainer_email='memsgyro-sim@users.noreply.github.com',
    description='Physics-based virtual MEMS vibratory gyroscope for ROS 2 Jazzy',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'memsgyro = memsgyro_sim.cli:main',
            'gyro_node = memsgyro_sim.ros.gyro_node:main',
            'rate_table = memsgyro_sim.ros.rate_table:main',
        ],
    },
)
