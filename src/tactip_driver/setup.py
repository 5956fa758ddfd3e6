from setuptools import find_packages, setup

package_name = 'tactip_driver'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Tactile perception team',
    maintainer_email='tactile@example.org',
    description='TacTip camera node, MCAP record and replay, recording-to-dataset converter.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'camera_node = tactip_driver.camera_node:main',
            'record = tactip_driver.record:main',
            'snapshot = tactip_driver.snapshot:main',
            'mcap_to_dataset = tactip_driver.mcap_to_dataset:main',
        ],
    },
)
