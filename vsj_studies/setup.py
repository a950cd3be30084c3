from setuptools import find_packages, setup

package_name = 'vsj_studies'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['data/*.npz']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='VSJ PPC maintainers',
    maintainer_email='vsj-ppc@example.org',
    description='ROS-free studies of the VSJ PPC: batch closed loops, rate study, tuner, '
                'Monte Carlo.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'vsj-rate-study = vsj_studies.rate_study:main',
            'vsj-tune = vsj_studies.tune:main',
            'vsj-montecarlo = vsj_studies.montecarlo:main',
            'vsj-batch-bench = vsj_studies.bench:main',
            'vsj-noise-study = vsj_studies.noise_study:main',
            'vsj-delay-study = vsj_studies.delay_study:main',
            'vsj-envelope-mc = vsj_studies.envelope_mc:main',
            'vsj-verify = vsj_studies.verify:main',
        ],
    },
)
