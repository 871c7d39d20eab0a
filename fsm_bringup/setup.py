"""ament_python set-up for colcon; pip installs the suite from the root pyproject.toml."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'fsm_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={'': ['py.typed', '*.yaml', '*.csv', '*.xml', 'foxglove/*.json']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('fsm_bringup/config/*.yaml')),
        ('share/' + package_name + '/config', glob('fsm_bringup/fsm_bringup/config/*.yaml')),
        ('share/' + package_name + '/foxglove', glob('fsm_bringup/foxglove/*.json')),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='FSM suite maintainers',
    maintainer_email='fsm-suite@example.com',
    description='Bring-up of the FSM suite: process launcher, parameter files, control CLI and the end-to-end demo.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'launch = fsm_bringup.entry:launch',
            'ctl = fsm_bringup.ctl:main',
            'demo = fsm_bringup.demo:main',
            'foxglove_bridge = fsm_bringup.entry:foxglove_bridge',
        ],
    },
)
