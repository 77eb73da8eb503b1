# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Install kew_estimator: ament_python package for colcon, plain package for pip."""
import os
from glob import glob

from setuptools import setup

package_name = 'kew_estimator'

# `ros2 run kew_estimator node` runs the executable <prefix>/lib/kew_estimator/node. It is
# installed as a data file, not a console script: a console script named `node` would
# land on PATH with a pip install and shadow Node.js. Under colcon the prefix is the
# package's install folder; under pip it is the environment's, off PATH either way.
console_scripts = ['kew-estimator = kew_estimator.apps.cli:main']

setup(
    name=package_name,
    version='0.1.0',
    packages=([package_name, 'msg_adapters']
              + [f'{package_name}.{sub}' for sub in ('core', 'io', 'ros', 'apps', 'sim')]
              + [f'{package_name}.apps.{app}' for app in ('monitor', 'report', 'campaign')]),
    # read through importlib.resources, so a wheel, an egg or colcon's install all work
    package_data={f'{package_name}.apps.monitor': ['static/*'],
                  f'{package_name}.apps.report': ['templates/*'],
                  f'{package_name}.apps.campaign': ['templates/*']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('lib/' + package_name, ['scripts/node']),
        ('share/' + package_name, ['package.xml', 'README.md']),
        ('share/' + package_name + '/config', sorted(glob('config/*.yaml'))
         + ['config/foxglove_layout.json']),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.launch.py'))),
        ('share/' + package_name + '/bags', sorted(glob('bags/*.json') + glob('bags/*.npz')
                                                   + glob('bags/*.md'))),
    ] + [('share/' + package_name + '/' + d, sorted(glob(d + '/*')))
         for d in sorted(glob('bags/case*')) if os.path.isdir(d)],
    install_requires=['setuptools'],
    # numba caches its compiled kernels beside the source files: no zipped install
    zip_safe=False,
    maintainer='kew_estimator developers',
    maintainer_email='dev@kew-estimator.invalid',
    description='Adaptive EKF estimating c.g. offsets and divert-thruster misalignments '
                'of a hovering KEW test vehicle from IRU and valve telemetry.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={'console_scripts': console_scripts},
)
