"""ament_python set-up for colcon; pip installs the suite from the root pyproject.toml."""

from setuptools import find_packages, setup

package_name = 'fsm_plant_sim'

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
    description='Voice-coil fast steering mirror plant simulator (paper equation 1), lock-step and real-time node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant_sim = fsm_plant_sim.entry:main',
        ],
    },
)
