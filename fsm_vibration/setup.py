"""ament_python set-up for colcon; pip installs the suite from the root pyproject.toml."""

from setuptools import find_packages, setup

package_name = 'fsm_vibration'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={'': ['py.typed', '*.yaml', '*.csv', '*.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='FSM suite maintainers',
    maintainer_email='fsm-suite@example.com',
    description='Vibration-table disturbance source: PSD random vibration, sine-on-random, mount transmissibility, replay.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'vibration_source = fsm_vibration.entry:main',
        ],
    },
)
