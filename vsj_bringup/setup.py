from glob import glob

from setuptools import find_packages, setup

package_name = 'vsj_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', sorted(glob('config/*.yaml') + glob('config/*.json'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='VSJ PPC maintainers',
    maintainer_email='vsj-ppc@example.org',
    description='Closed-loop harness, demos, recording, analysis, faults and benchmarks of the '
                'VSJ PPC package set (the ROS side; the studies are vsj_studies).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'vsj-demo = vsj_bringup.demo:main',
            'vsj-record = vsj_bringup.record:main',
            'vsj-analyze = vsj_bringup.analyze:main',
            'vsj-bench = vsj_bringup.bench:main',
            'vsj-host-probe = vsj_bringup.host_probe:main',
            'vsj-loop = vsj_bringup.loop:main',
            'vsj-live = vsj_bringup.live:main',
        ],
        'pytest11': ['vsj_loop = vsj_bringup.pytest_plugin'],
    },
)
