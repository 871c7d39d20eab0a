"""ament_python set-up for colcon; pip installs the suite from the root pyproject.toml."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'fsm_analysis'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={'': ['py.typed', '*.yaml', '*.csv', '*.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/scenarios', glob('fsm_analysis/scenarios/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='FSM suite maintainers',
    maintainer_email='fsm-suite@example.com',
    description='Analysis node (recorder and live spectra) and replay; offline experiment engine, scenarios, replication, metrics, bag analysis and system identification.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'analysis = fsm_analysis.entry:analysis',
            'replay = fsm_analysis.entry:replay',
            'experiment = fsm_analysis.cli.experiment:main',
            'analyze = fsm_analysis.cli.analyze:main',
            'sysid = fsm_analysis.cli.sysid:main',
        ],
    },
)
