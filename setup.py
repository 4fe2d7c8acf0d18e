from glob import glob

from setuptools import find_packages, setup

package_name = 'graph_opt'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test', 'test.*']),
    package_data={
        package_name: ['py.typed', 'data/*.g2o', 'data/maps/*.yaml', 'data/maps/*.pgm']
    },
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/rviz', glob('rviz/*.rviz')),
    ],
    zip_safe=True,
    maintainer='graph_opt maintainers',
    maintainer_email='graph_opt@example.com',
    description=(
        'Scores candidate paths for active graph-SLAM with weighted-Laplacian '
        'optimality criteria (Placed & Castellanos)'
    ),
    license='Apache-2.0',
    python_requires='>=3.10',
    tests_require=['pytest'],
    # setuptools >= 72 drops tests_require; colcon also reads extras_require['test'].
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'graph_opt = graph_opt.commands.entry_points:main',
            'criteria = graph_opt.commands.entry_points:criteria_main',
            'experiment = graph_opt.commands.entry_points:experiment_main',
            'replay = graph_opt.commands.entry_points:replay_main',
            'utility_server = graph_opt.ros.utility_server:main',
            'explorer = graph_opt.ros.explorer:main',
        ],
    },
)
