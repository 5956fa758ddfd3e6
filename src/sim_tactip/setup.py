from setuptools import find_packages, setup

package_name = 'sim_tactip'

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
    description='PyBullet TacTip simulation: stimuli, soft tip, renderer, sim camera, data sets.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'generate_dataset = sim_tactip.generate_dataset:main',
            'sim_camera = sim_tactip.camera_node:main',
            'plot_dataset = sim_tactip.plot_dataset:main',
        ],
    },
)
