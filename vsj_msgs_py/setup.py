from setuptools import find_packages, setup

package_name = 'vsj_msgs_py'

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
    description='Wire contract of the VSJ PPC package set (topics, joints, QoS, views, typestore).',
    license='Apache-2.0',
    entry_points={'console_scripts': []},
)
