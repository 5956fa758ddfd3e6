from setuptools import find_packages, setup

package_name = 'marker_tracker'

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
    description='TacTip marker detection, identity-keeping tracking and tap observations.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'tracker_node = marker_tracker.tracker_node:main',
            'detect = marker_tracker.detect_cli:main',
            'images_to_dataset = marker_tracker.images_to_dataset:main',
        ],
    },
)
