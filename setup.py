import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'airbrake_ros'
CONFIG_PATTERNS = ('*.yaml', '*.csv', '*.dbc', '*.json')


def config_data_files():
    """config/**/{*.yaml,*.csv,*.dbc,*.json} -> share/airbrake_ros/config/..., keeping subdirs."""
    base = 'share/' + package_name + '/config'
    by_dest = {base: []}
    for pattern in CONFIG_PATTERNS:
        for path in glob(os.path.join('config', '**', pattern), recursive=True):
            rel = os.path.relpath(os.path.dirname(path), 'config')
            dest = base if rel == '.' else base + '/' + rel.replace(os.sep, '/')
            by_dest.setdefault(dest, []).append(path)
    return [(dest, sorted(files)) for dest, files in sorted(by_dest.items())]


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test*']),
    data_files=[
        ('share/ament_index/resource_index/packages',
            ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # the launch files and the module of launch actions they share
        ('share/' + package_name + '/launch', sorted(glob('launch/*.py'))),
    ] + config_data_files(),
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='airbrake_ros developers',
    maintainer_email='airbrake_ros@example.com',
    description='Air-brake test bench: plant simulator, controllers, recorder (ROS 2 Jazzy).',
    license='BSD-3-Clause',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'plant_sim = airbrake_ros.nodes.plant_sim:main',
            'pid_controller = airbrake_ros.nodes.pid_controller:main',
            'reference_generator = airbrake_ros.nodes.reference_generator:main',
            'mcap_recorder = airbrake_ros.nodes.mcap_recorder:main',
            'prbs_exciter = airbrake_ros.nodes.prbs_exciter:main',
            'can_bridge = airbrake_ros.nodes.can_bridge:main',
            'valve_emulator = airbrake_ros.can.valve_emulator:main',
            'kalman_estimator = airbrake_ros.nodes.kalman_estimator:main',
            'gs_mpc = airbrake_ros.nodes.gs_mpc:main',
            'bag_player = airbrake_ros.nodes.bag_player:main',
            'live_view = airbrake_ros.nodes.live_view:main',
            'bench_container = airbrake_ros.nodes.bench_container:main',
            'airbrake = airbrake_ros.cli.main:main',
        ],
    },
)
