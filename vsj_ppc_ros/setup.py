from setuptools import find_packages, setup

package_name = 'vsj_ppc_ros'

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
    description='Prescribed performance controller (eqs 13-20) for a variable stiffness joint.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'vsj-ppc = vsj_ppc_ros.ppc_node:main',
            'vsj-reference = vsj_ppc_ros.reference_node:main',
        ],
    },
)
