"""Setup script for the invpend_ros ament_python package."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'invpend_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={'invpend_ros.dashboard': ['page.html']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/rviz', glob('viewers/*.rviz')),
        ('share/' + package_name + '/foxglove', glob('viewers/*.json')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='invpend_ros maintainers',
    maintainer_email='maintainers@invpend-ros.dev',
    description='Inverted pendulum on a cart balanced by LQR + Kalman filter (ROS 2).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'plant = invpend_ros.nodes.start:plant',
            'estimator = invpend_ros.nodes.start:estimator',
            'controller = invpend_ros.nodes.start:controller',
            'monitor = invpend_ros.nodes.start:monitor',
            'loop = invpend_ros.nodes.start:loop',
            'harness = invpend_ros.tools.entry:harness',
            'plot = invpend_ros.tools.entry:plot',
            'roa = invpend_ros.tools.entry:roa',
            'robustness = invpend_ros.tools.entry:robustness',
            'bench = invpend_ros.tools.entry:bench',
            'urdf = invpend_ros.tools.entry:urdf',
            'dashboard = invpend_ros.tools.entry:dashboard',
            'campaign = invpend_ros.tools.entry:campaign',
        ],
    },
)
