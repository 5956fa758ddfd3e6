from setuptools import find_packages, setup

package_name = 'mdn_perception'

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
    description='Mixture density networks and baselines for tactile perception under aliasing.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'train = mdn_perception.train_cli:main',
            'optimize = mdn_perception.optimize_cli:main',
            'experiment = mdn_perception.experiment_cli:main',
            'evaluate = mdn_perception.evaluate_cli:main',
            'predictor_node = mdn_perception.predictor_node:main',
        ],
    },
)
