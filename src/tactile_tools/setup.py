from setuptools import find_packages, setup

package_name = 'tactile_tools'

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
    description='Tools around the tactile graph: the Foxglove live view, collecting a '
    'training set on the rig.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'collect = tactile_tools.collect:main',
            'live_view = tactile_tools.live_view:main',
            'view_probe = tactile_tools.foxglove_client:main',
            'view_recording = tactile_tools.view_recording:main',
        ],
    },
)
