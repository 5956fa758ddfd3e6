from glob import glob

from setuptools import find_packages, setup

package_name = 'abb_rapid_bridge'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/rapid', glob('rapid/*.mod') + glob('rapid/*.md')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Tactile perception team',
    maintainer_email='tactile@example.org',
    description=(
        'RAPID wire protocol, RAPID server module, simulated controller and bridge node '
        'for the IRB 120.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'bridge_node = abb_rapid_bridge.bridge_node:main',
            'sim_controller = abb_rapid_bridge.sim_controller_node:main',
            'tap = abb_rapid_bridge.tap_cli:main',
        ],
    },
)
