from setuptools import find_packages, setup

package_name = 'vsj_bringup'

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
    maintainer='VSJ PPC maintainers',
    maintainer_email='vsj-ppc@example.org',
    description='Closed-loop harness, demos, studies and benchmarks of the VSJ PPC package set.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'vsj-demo = vsj_bringup.demo:main',
            'vsj-record = vsj_bringup.record:main',
            'vsj-analyze = vsj_bringup.analyze:main',
            'vsj-rate-study = vsj_bringup.rate_study:main',
            'vsj-tune = vsj_bringup.tune:main',
            'vsj-montecarlo = vsj_bringup.montecarlo:main',
            'vsj-bench = vsj_bringup.bench:main',
            'vsj-batch-bench = vsj_bringup.batch:main',
        ],
        'pytest11': ['vsj_loop = vsj_bringup.pytest_plugin'],
    },
)
