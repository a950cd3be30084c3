from setuptools import find_packages, setup

package_name = 'vsj_sim_ros'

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
    description='CompAct-VSA variable stiffness joint simulator (eqs 6-12) as a ROS 2 node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'vsj-sim = vsj_sim_ros.sim_node:main',
            'vsj-sim-drive = vsj_sim_ros.driver:main',
        ],
    },
)
