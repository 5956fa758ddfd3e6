from setuptools import find_packages, setup

package_name = 'tactile_common'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', ['config/sim_scene.yaml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Tactile perception team',
    maintainer_email='tactile@example.org',
    description='Shared pieces of the TacTip perception graph.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'graph_probe = tactile_common.bringup:main',
            'parameter_docs = tactile_common.parameter_docs:main',
        ],
    },
)
