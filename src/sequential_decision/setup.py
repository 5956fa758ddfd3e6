from setuptools import find_packages, setup

package_name = 'sequential_decision'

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
    description='The closed loop: sequential tactile decisions with re-taps, fusion and policies.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'decision_node = sequential_decision.decision_node:main',
            'episodes = sequential_decision.episodes_cli:main',
            'ambiguity_map = sequential_decision.ambiguity_cli:main',
        ],
    },
)
